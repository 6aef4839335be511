"""From a wheel in a fresh venv, in an empty directory: ``softplc init .`` and the README's
demo write every file the README lists, experiment.blf included.

The wheel is built from this checkout (``pip wheel --no-deps``), installed with
``--no-deps`` into a fresh venv; the dependencies (numpy, scipy, python-can, ...) are taken
from the running interpreter's site-packages through a ``.pth`` line, which adds that
directory to ``sys.path`` behind the venv's own (a path added that way has its own ``.pth``
files, e.g. an editable install's finder, *not* processed: the wheel's copy is what runs).
"""

import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the files of the README's "report in --out" list
DEMO_FILES = ("result.json", "experiment.blf", "experiment.csv", "experiment.meta.json",
              "experiment.png", "bode.png", "validation.png", "classic_experiment.png",
              "diagnostics.json")


def _run(cmd: list[str], cwd: Path, timeout: float) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


def _build_wheel(dist: Path) -> Path:
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(ROOT)]
    res = _run(cmd, dist, 120)
    if res.returncode != 0:   # no index reachable for the isolated build: use ours
        res = _run([*cmd, "--no-build-isolation"], dist, 120)
    if res.returncode != 0:
        pytest.skip(f"cannot build the wheel here: {res.stderr[-400:]}")
    return next(dist.glob("softplc_autotuner-*.whl"))


def test_wheel_in_a_fresh_venv_runs_init_and_the_demo_from_an_empty_dir(tmp_path):
    wheel = _build_wheel(tmp_path)
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     tmp_path, 30).stdout.strip())
    (site / "_softplc_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    res = _run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)],
               tmp_path, 120)
    assert res.returncode == 0, res.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    where = _run([str(py), "-c", "import plc_runtime, softplc_configs; "
                  "print(plc_runtime.__file__); print(softplc_configs.__file__)"], empty, 30)
    assert where.returncode == 0, where.stderr
    assert all(str(site) in line for line in where.stdout.split()), where.stdout  # the wheel's
    softplc = str(env_dir / "bin" / "softplc")
    init = _run([softplc, "init", "."], empty, 60)
    assert init.returncode == 0, init.stderr
    assert (empty / "configs" / "double_tank.yaml").is_file()
    assert (empty / "configs" / "softplc.dbc").is_file()
    demo = _run([softplc, "run", "configs/double_tank.yaml", "--out", "out/demo"], empty, 240)
    assert demo.returncode == 0, demo.stderr[-2000:]
    assert "CAN-frame recording unavailable" not in demo.stderr
    missing = [f for f in DEMO_FILES if not (empty / "out" / "demo" / f).is_file()]
    assert not missing, f"missing {missing}; stderr: {demo.stderr[-1500:]}"
    assert (empty / "out" / "demo" / "experiment.blf").stat().st_size > 1000
