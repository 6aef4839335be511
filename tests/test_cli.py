"""The softplc command line: version, help, run, exit codes, nothing starts on bad config."""

import json
import subprocess
import sys
from pathlib import Path

from plc_runtime import __version__
from plc_runtime.apps.cli import EXIT_CONFIG, EXIT_FAULT, EXIT_OK, main

ROOT = Path(__file__).resolve().parents[1]
DEMO = str(ROOT / "configs" / "runtime_demo.yaml")


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"softplc {__version__}"


def test_help_lists_commands(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for cmd in ("run", "replay", "worker", "batch", "io-node"):
        assert cmd in out
    assert main(["run", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--realtime" in out and "--duration" in out and "exit codes" in out


def test_run_demo_writes_diagnostics(tmp_path, capsys):
    out = tmp_path / "out"
    extra = tmp_path / "d.json"
    rc = main(["run", DEMO, "--sim", "--duration", "5", "--out", str(out),
               "--diagnostics-json", str(extra)])
    assert rc == EXIT_OK
    text = capsys.readouterr().out
    assert "control" in text and "latency" in text
    rep = json.loads((out / "diagnostics.json").read_text())
    assert rep == json.loads(extra.read_text())
    assert [t["task"] for t in rep["tasks"]] == ["control", "panel"]
    assert rep["tasks"][0]["cycles"] == 50 and rep["faulted"] is False
    assert (out / "trace.csv").read_text().splitlines()[0] == "t,sp,y,u"


def test_invalid_config_exit_2_one_line_nothing_started(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(Path(DEMO).read_text().replace("interval: 0.1", "interval: -0.1"))
    out = tmp_path / "never"
    rc = main(["run", str(bad), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == EXIT_CONFIG
    assert len(err.splitlines()) == 1
    assert f"{bad}:tasks[0].interval: must be > 0" in err
    assert not out.exists()  # nothing ran, nothing written


def test_bad_override_is_a_config_error(capsys):
    assert main(["run", DEMO, "--duration", "-1"]) == EXIT_CONFIG
    assert "--duration" in capsys.readouterr().err


def test_fault_gives_exit_1(tmp_path, capsys):
    cfg = tmp_path / "fault.yaml"
    # a program type registered by this test module, loaded through runtime.plugins
    cfg.write_text(
        "runtime: {duration: 1.0, handoff: none, plugins: [test_cli]}\n"
        "image:\n  - {name: u, direction: output, safe: 0.0}\n"
        "tasks:\n  - name: t\n    interval: 0.1\n"
        "    programs:\n      - {type: cli_test_boom}\n")
    assert main(["run", str(cfg)]) == EXIT_FAULT
    assert "faulted" in capsys.readouterr().err


class _Boom:
    name = "boom"

    def run(self, ctx):
        if ctx.cycle == 2:
            raise RuntimeError("deliberate")

    def on_fault(self, ctx):
        pass

    def close(self):
        pass


def _make_boom(params, where, build):
    return _Boom()


from plc_runtime.config.registry import register_program  # noqa: E402

register_program("cli_test_boom", _make_boom, replace=True)


def test_python_dash_m():
    r = subprocess.run([sys.executable, "-m", "plc_runtime", "--version"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == f"softplc {__version__}"


def test_unavailable_subcommand_is_reported_not_fatal(monkeypatch, capsys):
    import plc_runtime.apps.cli as cli

    monkeypatch.setitem(cli.PLUGIN_COMMANDS, "batch",
                        ("no_such_module_xyz", "add_arguments", "main", "batch things"))
    assert main(["--help"]) == 0
    assert "unavailable" in capsys.readouterr().out
    assert main(["batch"]) == EXIT_CONFIG
    assert "unavailable" in capsys.readouterr().err
    assert main(["--version"]) == 0  # the rest still works


def test_sigterm_stops_a_realtime_run_cleanly(tmp_path):
    """SIGTERM is handled like Ctrl-C: safe outputs, drivers closed, report written, 130."""
    import signal
    import subprocess
    import sys
    import threading
    import time
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "plc_runtime", "-v", "run",
         str(root / "configs/runtime_demo.yaml"), "--realtime", "--duration", "60",
         "--out", str(out)],
        cwd=str(root), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    started = threading.Event()

    def read_stderr() -> None:  # wait for the executor's "run started" (INFO with -v)
        for line in proc.stderr:
            lines.append(line)
            if "run started" in line:
                started.set()

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    try:
        assert started.wait(60), "".join(lines)[-2000:]
        time.sleep(0.5)
        assert proc.poll() is None, "".join(lines)[-2000:]
        proc.send_signal(signal.SIGTERM)
        stdout = proc.stdout.read()
        proc.wait(timeout=30)
        reader.join(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    stderr = "".join(lines)
    assert proc.returncode == 130, stderr[-2000:]
    assert "interrupted" in stdout + stderr
    assert (out / "diagnostics.json").exists()


def test_sigterm_before_the_run_started_is_a_clean_interrupt(tmp_path, monkeypatch, capsys):
    """A SIGTERM that arrives while the configuration is loaded or the drivers open (the
    scan loop has not started) ends with 130 and one line, not a traceback or -15."""
    import signal

    import plc_runtime.config.registry as registry

    real_build = registry.build_executor

    def build_then_sigterm(*args, **kwargs):
        executor = real_build(*args, **kwargs)
        signal.raise_signal(signal.SIGTERM)  # handled: becomes KeyboardInterrupt here
        return executor

    monkeypatch.setattr(registry, "build_executor", build_then_sigterm)
    before = signal.getsignal(signal.SIGTERM)
    rc = main(["run", DEMO, "--sim", "--duration", "1", "--out", str(tmp_path / "o")])
    assert rc == 130
    assert "interrupted before the run started" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGTERM) is before  # the previous handler is back


def test_unwritable_out_dir_is_reported_and_the_exit_code_kept(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    rc = main(["run", DEMO, "--sim", "--duration", "1", "--out", str(blocker / "out")])
    # an --out that cannot be a directory is an invalid option, refused before anything
    # is built or run (exit 2, one line naming --out)
    assert rc == EXIT_CONFIG
    err = capsys.readouterr().err
    assert f"softplc run: error: --out {blocker / 'out'}: cannot create the directory" in err
    assert "Traceback" not in err


def test_out_that_is_a_file_is_refused_before_the_run(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["run", DEMO, "--sim", "--duration", "1", "--out", str(blocker)]) == EXIT_CONFIG
    assert "exists and is not a directory" in capsys.readouterr().err


def test_unwritable_diagnostics_file_is_reported_and_the_exit_code_kept(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    rc = main(["run", DEMO, "--sim", "--duration", "1",
               "--diagnostics-json", str(blocker / "d.json")])
    assert rc == EXIT_OK
    assert "cannot write" in capsys.readouterr().err
