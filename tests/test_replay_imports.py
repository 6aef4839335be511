"""What the replay path imports: the model, metric and tuning modules need numpy only, and a
``softplc replay`` loads no simulation, CAN, plotting, configuration or process-pool code.

Each probe runs in a fresh interpreter (``sys.modules`` of this one holds whatever other
tests imported)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from identification.experiment import Experiment
from identification.readers.csv_log import write_csv
from identification.synthetic import relay_experiment

ROOT = Path(__file__).resolve().parents[1]

LIGHT = ("plant_sim", "plant_sim.lti", "identification.models", "identification.bode_view",
         "identification.metrics", "identification.tuning", "identification.api",
         "identification.cli", "identification.report", "identification.result")
# loaded by neither the replay of a CSV log nor the modules above
NOT_ON_THE_REPLAY_PATH = ("scipy.signal", "scipy.stats", "can", "cantools", "matplotlib",
                          "yaml", "dask", "concurrent.futures.process", "plant_sim.batch",
                          "plant_sim.factory", "plant_sim.double_tank", "plant_sim.noise",
                          "plant_sim.bank", "identification.plot", "identification.cluster",
                          "identification.synthetic", "plc_runtime.config",
                          "plc_runtime.programs")


def _loaded_after(code: str, *argv: str) -> tuple[int, set[str]]:
    probe = (f"import sys, json\n{code}\n"
             "print('MODULES=' + json.dumps(sorted(sys.modules)))\n")
    p = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True,
                       cwd=ROOT)
    line = next((x for x in p.stdout.splitlines() if x.startswith("MODULES=")), None)
    assert line is not None, p.stderr
    return p.returncode, set(json.loads(line[len("MODULES="):]))


def test_model_metric_and_tuning_modules_import_no_scipy():
    rc, loaded = _loaded_after("import " + ", ".join(LIGHT))
    assert rc == 0
    assert "numpy" in loaded and set(LIGHT) <= loaded
    assert sorted(m for m in loaded if m.split(".")[0] == "scipy") == []
    assert sorted(set(NOT_ON_THE_REPLAY_PATH) & loaded) == []


def test_a_replay_loads_only_the_identification(tmp_path):
    log, out = tmp_path / "exp.csv", tmp_path / "r.json"
    write_csv(str(log), Experiment.from_dict(relay_experiment(
        [0.1], [1.0, 0.7, 0.1], 1.5, h=0.1, design="Rel2Ch0", noise_sigma=0.002)))
    rc, loaded = _loaded_after(
        "from plc_runtime.apps.cli import main\n"
        "rc = main(['replay', sys.argv[1], '--json', sys.argv[2], '--no-bode'])\n"
        "assert rc == 0, rc", str(log), str(out))
    assert rc == 0
    assert json.loads(out.read_text())["best"] in {"fotd", "sotd", "soztd", "toztd"}
    assert {"identification.identify", "scipy.optimize"} <= loaded  # it did identify
    assert sorted(set(NOT_ON_THE_REPLAY_PATH) & loaded) == []
