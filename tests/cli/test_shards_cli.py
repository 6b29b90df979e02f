"""`scorecard shards ...` on shard maps: the files it writes (and the committed docker ones are
what it writes), nginx's own check of the config, `which`, and maps refused with the field named."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from typer.testing import CliRunner

from scorecard.cli.main import app
from scorecard.service.sharding import ShardMapError, load_shard_map, shard_for
from scorecard.service.sharding.fleet import find_nginx

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"
MAP = """\
proxy: {listen: "127.0.0.1:18750"}
shards:
  - {name: a, address: "127.0.0.1:18751", data_dir: data/a}
  - {name: b, address: "127.0.0.1:18752", data_dir: data/b}
keys_file: keys.yaml
"""


def invoke(*args: str) -> str:
    res = CliRunner().invoke(app, ["shards", *args])
    assert res.exit_code == 0, res.output
    return res.output


def test_nginx_accepts_the_config_written_from_a_shard_map(tmp_path: Path) -> None:
    (tmp_path / "shards.yaml").write_text(MAP)
    invoke("nginx-config", str(tmp_path / "shards.yaml"), "--out", str(tmp_path / "proxy"))
    conf = tmp_path / "proxy" / "nginx.conf"
    assert (tmp_path / "proxy" / "shards.js").is_file()
    assert "hash $scorecard_buffer consistent" in conf.read_text() and "proxy_next_upstream off" in conf.read_text()
    out = subprocess.run([find_nginx(), "-t", "-p", f"{tmp_path / 'proxy'}/", "-c", str(conf)],
                         capture_output=True, text=True, timeout=30)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert invoke("nginx-config", str(tmp_path / "shards.yaml")) == conf.read_text()  # printed: the same


def test_the_committed_compose_files_are_what_the_shard_map_writes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(ROOT)  # the files name the map by its path from the repository root
    conf = invoke("nginx-config", "docker/shards.yaml")
    invoke("compose", "docker/shards.yaml", "--out", str(tmp_path / "compose.yaml"))
    assert conf == (DOCKER / "nginx.sharded.conf").read_text()
    assert (tmp_path / "compose.yaml").read_text() == (DOCKER / "compose.sharded.yaml").read_text()


def test_which_names_the_shard_of_each_buffer(tmp_path: Path) -> None:
    (tmp_path / "shards.yaml").write_text(MAP)
    loaded = load_shard_map(tmp_path / "shards.yaml")
    names = [f"robot-{i}" for i in range(8)]
    lines = invoke("which", str(tmp_path / "shards.yaml"), *names).splitlines()
    assert lines == [f"{n}\t{shard_for(loaded, n)}" for n in names]
    assert {line.split()[1] for line in lines} == {"a", "b"}
    assert loaded.shards[0].data_dir == tmp_path / "data" / "a" and loaded.keys_file == tmp_path / "keys.yaml"


@pytest.mark.parametrize(("text", "field"), [
    ("shards: []", "shards"),
    ("shards: [{name: a, address: nowhere, data_dir: x}]", "shards[0].address"),
    ("shards: [{name: a, address: 'h:0', data_dir: x}]", "shards[0].address"),
    ("shards: [{name: '-a', address: 'h:1', data_dir: x}]", "shards[0].name"),
    ("shards: [{name: a, address: 'h:1', data_dir: x}, {name: a, address: 'h:2', data_dir: y}]", "shards[1].name"),
    ("shards: [{name: a, address: 'h:1', data_dir: x}, {name: b, address: 'h:1', data_dir: y}]", "shards[1].address"),
    ("shards: [{name: a, address: 'h:1', data_dir: x}, {name: b, address: 'h:2', data_dir: x}]", "shards[1].data_dir"),
    ("shards: [{name: a, address: 'h:1', data_dir: x, port: 3}]", "shards[0].port"),
    ("proxy: {listen: 8750}\nshards: [{name: a, address: 'h:1', data_dir: x}]", "proxy.listen"),
])  # fmt: skip
def test_a_bad_shard_map_is_refused_naming_the_field(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "shards.yaml"
    path.write_text(text)
    with pytest.raises(ShardMapError, match=field.replace("[", r"\[").replace(".", r"\.")):
        load_shard_map(path)
    res = CliRunner().invoke(app, ["shards", "which", str(path), "x"])
    assert res.exit_code == 2 and field in res.output


def test_compose_needs_service_names_and_the_keys_secret(tmp_path: Path) -> None:
    path = tmp_path / "shards.yaml"
    path.write_text(MAP)  # loopback addresses and a keys_file: fit to run here, not in compose
    res = CliRunner().invoke(app, ["shards", "compose", str(path)])
    assert res.exit_code == 2 and "keys_file" in res.output
    path.write_text(MAP.replace("keys_file: keys.yaml\n", ""))
    res = CliRunner().invoke(app, ["shards", "compose", str(path)])
    assert res.exit_code == 2 and "compose service name" in res.output
