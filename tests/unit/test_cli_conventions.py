"""The CLI's conventions: --version, --json (one JSON document on stdout) on every command that
prints results, and the log settings (-v, --log-level, CLOUDSKETCH_LOG_LEVEL/_FORMAT)."""

from __future__ import annotations

import json
import logging
from importlib.metadata import version

import pytest
import trimesh

from clients.cli.main import build_parser, main

RESULT_COMMANDS = (
    ["index", "build", "--models", "m", "--out", "o"],
    ["index", "merge", "--shards", "s", "--out", "o"],
    ["index", "calibrate", "--index", "i", "--sketches", "s"],
    ["demo"],
    ["eval", "loop"],
)


@pytest.fixture(autouse=True)
def root_logger(monkeypatch):
    """The root logger as it was after each test: its level, and no handler of configure()'s."""
    root = logging.getLogger()
    monkeypatch.setattr(root, "level", root.level)
    yield root
    for h in [h for h in root.handlers if h.get_name() == "cloudsketch"]:
        root.removeHandler(h)


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"cloudsketch {version('cloudsketch')}"


@pytest.mark.parametrize("command", RESULT_COMMANDS, ids=lambda c: " ".join(c[:2]))
def test_every_command_that_prints_results_takes_json(command):
    at = 2 if command[0] == "index" else 1  # eval's options after its `what` go to the evaluation
    assert build_parser().parse_args([*command[:at], "--json", *command[at:]]).json
    assert not build_parser().parse_args(command).json


def test_eval_json_prints_the_evaluation_as_one_document(tmp_path, capsys):
    for name, mesh in (
        ("1", trimesh.creation.icosphere(subdivisions=3)),
        ("2", trimesh.creation.capsule(height=1.0, radius=0.5, count=[24, 24])),
    ):
        (tmp_path / "Blob").mkdir(exist_ok=True)
        mesh.export(tmp_path / "Blob" / f"{name}.off")
    out = tmp_path / "r.json"
    assert (
        main(
            [
                "eval",
                "--json",
                "reconstruction",
                "--models",
                str(tmp_path),
                "--classes",
                "Blob",
                "--points",
                "600",
                "--samples",
                "2000",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    printed = json.loads(captured.out)  # the whole of stdout: no table, no "wrote"
    assert printed["config"]["n_models"] == 2 and printed == json.loads(out.read_text())
    assert f"wrote {out}" in captured.err


@pytest.mark.parametrize(
    ("argv", "env", "level"),
    [
        (["serve", "align"], {}, logging.INFO),  # a service logs each call by default
        (["up"], {}, logging.INFO),
        (["search", "x.png"], {}, logging.WARNING),
        (["search", "x.png"], {"CLOUDSKETCH_LOG_LEVEL": "debug"}, logging.DEBUG),
        (["serve", "align"], {"CLOUDSKETCH_LOG_LEVEL": "ERROR"}, logging.ERROR),
        (["-v", "search", "x.png"], {"CLOUDSKETCH_LOG_LEVEL": "ERROR"}, logging.INFO),  # the flag wins
        (["-vv", "search", "x.png"], {}, logging.DEBUG),
        (["--log-level", "warning", "serve", "align"], {}, logging.WARNING),
    ],
)
def test_log_level(argv, env, level, monkeypatch):
    from clients.cli.main import configure_logging

    for key, value in env.items():
        monkeypatch.setenv(key, value)
    configure_logging(build_parser().parse_args(argv))
    assert logging.getLogger().level == level


def test_log_format_json_and_bad_settings(monkeypatch, capsys, root_logger):
    from clients.cli.main import configure_logging

    configure_logging(build_parser().parse_args(["--log-format", "json", "serve", "align"]))
    logging.getLogger("cloudsketch.test").info("hello %s", "there")
    line = json.loads(capsys.readouterr().err.strip().splitlines()[-1])
    assert line["msg"] == "hello there" and line["level"] == "INFO" and line["logger"] == "cloudsketch.test"
    monkeypatch.setenv("CLOUDSKETCH_LOG_FORMAT", "xml")
    with pytest.raises(SystemExit, match="text or json"):
        configure_logging(build_parser().parse_args(["serve", "align"]))
    monkeypatch.delenv("CLOUDSKETCH_LOG_FORMAT")
    with pytest.raises(SystemExit, match="log level"):
        configure_logging(build_parser().parse_args(["--log-level", "loud", "serve", "align"]))
    configure_logging(build_parser().parse_args(["--log-format", "text", "serve", "align"]))  # again: replaced
    assert [h.get_name() for h in root_logger.handlers].count("cloudsketch") == 1


def test_index_build_json_is_the_new_index_summary(psb_dir, tmp_path, capsys):
    import shutil

    models = tmp_path / "models"
    for cls in ("Chair", "Cup"):
        (models / cls).mkdir(parents=True)
        shutil.copy(min((psb_dir / cls).glob("*.off"), key=lambda p: int(p.stem)), models / cls)
    assert (
        main(
            [
                "index",
                "build",
                "--models",
                str(models),
                "--out",
                str(tmp_path / "idx"),
                "--descriptor",
                "galif-bof",
                "--view-set",
                "fibonacci-20",
                "--vocab-size",
                "32",
                "--workers",
                "1",
                "--json",
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    summary = json.loads(captured.out)  # all of stdout; no progress bar or summary line for people
    assert summary["index"] == str(tmp_path / "idx") and summary["models"] == 2 and summary["views"] == 40
    assert summary["categories"] == ["Chair", "Cup"] and summary["calibration"] is None
    assert "render+features" not in captured.err
