from typer.testing import CliRunner

from scorecard.cli.main import app
from scorecard.trainer.scalars import ScalarLogger, read_scalars


def test_plot_command_writes_png(tmp_path):
    run = tmp_path / "run"
    log = ScalarLogger(run)
    for step in range(1, 6):
        log.log(step * 100, {"train/return": float(step), "train/success": step / 10})
    log.close()
    assert read_scalars(run / "scalars.csv")["train/return"] == ([100, 200, 300, 400, 500], [1.0, 2.0, 3.0, 4.0, 5.0])
    out = tmp_path / "curves.png"
    res = CliRunner().invoke(app, ["plot", str(run), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_fresh_run_starts_its_scalars_anew_and_a_resumed_one_appends(tmp_path):
    for append, value in ((False, 1.0), (False, 2.0), (True, 3.0)):
        log = ScalarLogger(tmp_path, append=append)
        log.log(100, {"train/return": value})
        log.close()
    assert read_scalars(tmp_path / "scalars.csv")["train/return"] == ([100, 100], [2.0, 3.0])


def test_reproduce_and_fleet_reject_bad_options(tmp_path):
    res = CliRunner().invoke(app, ["reproduce", "--mode", "fast"])
    assert res.exit_code == 2 and "--mode" in res.output and "'quick'" in res.output
    res = CliRunner().invoke(
        app, ["reproduce", "--memory", "memory://", "--checkpoints", str(tmp_path), "--no-progress"]
    )
    assert res.exit_code != 0 and "missing checkpoints" in str(res.exception)
    res = CliRunner().invoke(app, ["reproduce", "--tables", "table2,table9"])
    assert res.exit_code == 2 and "table9" in res.output
    # A loopback service is out of a cluster's reach: refused before anything connects.
    res = CliRunner().invoke(app, ["reproduce", "--ray", "127.0.0.1:1", "--memory", "serve"])
    assert res.exit_code == 2 and "--memory" in res.output and "loopback" in res.output
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"")
    res = CliRunner().invoke(app, ["fleet", "run", str(ckpt), "--buffer-mode", "trained"])
    assert res.exit_code == 2 and "--buffer-mode" in res.output and "'online'" in res.output
    res = CliRunner().invoke(app, ["fleet", "run", str(ckpt), "--agents", "2", "--buffers", "3"])
    assert res.exit_code == 2 and "3 buffers for 2 agents" in res.output
    res = CliRunner().invoke(app, ["fleet", "run", str(ckpt), "--ray", "local", "--memory", "memory://"])
    assert res.exit_code == 2 and "HTTP" in res.output
    for options in (["--compare"], ["--pool", str(ckpt)], ["--block", "4"], ["--control", "trained"]):
        res = CliRunner().invoke(app, ["fleet", "run", str(ckpt), *options])  # other commands' options
        assert res.exit_code == 2 and "No such option" in res.output, options
    for options in (["--buffers", "2"], ["--step-period", "0.1"], ["--save", "x.json"]):
        res = CliRunner().invoke(app, ["fleet", "compare", str(ckpt), *options])
        assert res.exit_code == 2 and "No such option" in res.output, options


# (command, takes a checkpoint first, option, one of its choices)
CHOICES = (
    (["eval"], True, "--episode-set", "site-ood"),
    (["eval"], True, "--setting", "both"),
    (["eval"], True, "--labels", "sign_return"),
    (["eval"], True, "--set-sampling", "config"),
    (["fleet", "run"], True, "--buffer-mode", "both"),
    (["fleet", "compare"], True, "--control", "trained"),
    (["curate-effect"], True, "--select", "scene"),
    (["sim", "render"], False, "--policy", "follower"),
    (["sim", "baselines"], False, "--set-name", "nocrowd"),
    (["reproduce"], False, "--mode", "full"),
)


def test_choices_are_listed_and_other_values_refused(tmp_path):
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"")
    for command, takes_checkpoint, option, good in CHOICES:
        res = CliRunner().invoke(app, [*command, "--help"], env={"COLUMNS": "250"})  # one line per option
        line = next(line for line in res.output.splitlines() if f" {option} " in line)
        assert res.exit_code == 0 and f"|{good}|" in line.replace("<", "|").replace(">", "|"), line
        args = [*command, *([str(ckpt)] if takes_checkpoint else []), option, "nonsense"]
        res = CliRunner().invoke(app, args)
        assert res.exit_code == 2 and option in res.output and f"'{good}'" in res.output, (args, res.output)
