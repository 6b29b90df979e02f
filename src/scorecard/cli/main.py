"""`scorecard`: one command tree for the service, the demo, the simulator and the trainer.

Every part of the tree is a typer app in its own module of src/scorecard/cli/, mounted here one way,
`app.add_typer`: with a name it is a group (`scorecard fleet ...`, `scorecard sim ...`), without
one its commands sit at the top level (`scorecard serve`, `scorecard train ...`). A new group is
one module with an `app` and one `add_typer` line below. Each command is a thin layer: it parses
and checks its options, calls one function of the trainer or the studies, and prints; the
choices shared by several commands are in options.py, the default checkpoints in models.py.

The modules import their heavy parts (torch, the simulator, the web server) inside the commands:
`scorecard --help` and `scorecard serve --help` load neither (tests/cli/test_cli_tree.py checks it).
"""

from __future__ import annotations

import typer

from scorecard.cli.curate import app as curate_app
from scorecard.cli.demo import app as demo_app
from scorecard.cli.evaluate import app as evaluate_app
from scorecard.cli.fleet import app as fleet_app
from scorecard.cli.memory import app as memory_app
from scorecard.cli.models import app as models_app
from scorecard.cli.reproduce import app as reproduce_app
from scorecard.cli.serve import app as serve_app
from scorecard.cli.shards import app as shards_app
from scorecard.cli.sim import app as sim_app
from scorecard.cli.train import app as train_app

app = typer.Typer(
    help="Scorecard: advantage-driven explicit memory for social navigation.",
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
)
app.add_typer(serve_app)  # serve
app.add_typer(demo_app)  # demo
app.add_typer(train_app)  # train, plot
app.add_typer(evaluate_app)  # eval, compare, outcomes, table1
app.add_typer(reproduce_app)  # reproduce
app.add_typer(curate_app)  # curate-effect
app.add_typer(fleet_app, name="fleet")
app.add_typer(sim_app, name="sim")
app.add_typer(memory_app, name="memory")
app.add_typer(models_app, name="models")
app.add_typer(shards_app, name="shards")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
