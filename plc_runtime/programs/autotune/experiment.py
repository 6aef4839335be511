"""The ``experiment`` program: one autotuner experiment from the first scan (the batch's
job, ``autotune()``'s), then the run stops.

The tuner drives ``cv`` directly (open loop from the operating point ``u0``); at DONE or
ABORT the output returns to ``u0`` and the run stops. ``experiment`` and ``tuner`` hold the
outcome after the run.

RelAuto (``design: RelAuto``): at every checkpoint of the block (a complete RelK record)
the log so far goes to the identification worker through the non-blocking hand-off; the
scan only polls the tickets (relauto.py). The first result whose tuning is certain sets
the block's ``certain`` input (it stops in that scan) and becomes ``certain_result``; a
result without the key counts as not certain, so the block's time limit or
``auto_max_switches`` ends the experiment. ``auto_results`` lists every checkpoint's
outcome (the model's ν-gap bound, certain or not, or the worker's error).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from function_blocks.classic_relay import ClassicRelayAutotuner
from function_blocks.relay_experiment import RelayExperiment
from function_blocks.sequencer import Autotuner, Design
from plc_runtime.config.schema import REQUIRED, Key, Section, declare, fail, key_path
from plc_runtime.core.program import Program, ScanContext
from plc_runtime.programs.autotune.config import AUTOTUNE_PARAMS
from plc_runtime.programs.autotune.handoff import submit
from plc_runtime.programs.relauto import CheckpointWatch

# Inputs of the blocks the session's autotune section does not offer (it sets them itself
# or keeps the blocks' defaults); an experiment entry may give them.
BLOCK_ONLY_KEYS = (
    Key("ramp_start", "number", None, "the exponential start's first amplitude A0/Δu "
        "(omitted: the block's 1/64)", gt=0.0, max=1.0),
    Key("chirp_amplitude", "number", None, "the chirp's amplitude (omitted: the relay's "
        "Δu_eff)", units="cv units", gt=0.0, max=1e12),
    Key("max_bad_samples", "integer", None, "consecutive non-finite y tolerated (held) "
        "before ABORT (omitted: 3)", min=0, max=10**6),
    Key("u_min", "number", None, "output clamp, lower (omitted: none)", units="cv units",
        min=-1e300, max=1e300),
    Key("u_max", "number", None, "output clamp, upper (omitted: none)", units="cv units",
        min=-1e300, max=1e300),
    Key("min_switches", "integer", None, "classic: never stationary before this many "
        "switches (omitted: 4)", min=1, max=10**6),
    Key("max_switches", "integer", None, "classic: DONE (not stationary) at this count "
        "(omitted: 12)", min=1, max=10**6),
    Key("tolerance", "number", None, "classic: relative agreement of periods and "
        "amplitudes that counts as stationary (omitted: 0.05)", gt=0.0, max=1.0),
    Key("process_gain", "number", None, "classic: K_p for AMIGO's κ (omitted: estimated)",
        min=-1e12, max=1e12),
)

EXPERIMENT_AUTOTUNE_PARAMS = declare("program experiment.autotune", Section("autotune", (
    *(replace(key, default=None) for key in AUTOTUNE_PARAMS.keys), *BLOCK_ONLY_KEYS),
    doc="The experiment's block inputs: the keys of autotune_session.autotune (with their "
        "ranges) and a few more. Only the keys given are passed on; the others keep the "
        "block's own default (classic: true runs ClassicRelayAutotuner, which takes "
        "neither design nor gamma)."))

EXPERIMENT_PARAMS = declare("program experiment", Section("experiment", (
    Key("pv", "var", REQUIRED, "measured process value (REAL)"),
    Key("cv", "var", REQUIRED, "the experiment's output to the plant (REAL)"),
    Key("u0", "number", 0.0, "the operating point: the output before and after",
        units="cv units"),
    Key("classic", "bool", False, "run the classic relay autotuner instead of ours"),
    Key("autotune", "mapping", {}, "the block's inputs (only the keys given are passed "
        "on)", section=EXPERIMENT_AUTOTUNE_PARAMS),
    Key("true_model", "any", None, "[num, den, delay]: the true process, passed to the "
        "identification for the ν-gap (null: none)"),
), doc="One autotuner experiment from the first scan, then the run stops (the batch's "
       "and autotune()'s program)."))


class ExperimentRun(Program):
    """Run one autotuner experiment from the first scan, then stop the run (module doc)."""

    name = "experiment"

    def __init__(self, pv: str, cv: str, u0: float, tuner: RelayExperiment,
                 true_model: Any = None) -> None:
        self.pv, self.cv, self.u0 = pv, cv, u0
        self.tuner: Any = tuner  # an Autotuner (RelAuto: checkpoint, certain) or the classic
        self.true_model = true_model
        self.experiment: dict[str, Any] | None = None
        self.watch = CheckpointWatch(submit, true_model)

    @property
    def auto_results(self) -> list[dict[str, Any]]:
        """Every checkpoint's answer (certainty, certain, result or error)."""
        return self.watch.answers

    @property
    def certain_result(self) -> dict[str, Any] | None:
        """The first result the worker reported certain (None: none was)."""
        return self.watch.certain_result

    def run(self, ctx: ScanContext) -> None:
        at = self.tuner
        self.watch.poll(at, ctx.now)
        at(ctx.dt, start=True, y=ctx.image[self.pv], u0=self.u0)
        if at.active:
            ctx.image[self.cv] = at.u
            if getattr(at, "auto", False):
                self.watch.submit_new(ctx.handoff, at, ctx.now)
            return
        ctx.image[self.cv] = self.u0
        if self.experiment is None and (at.done or at.aborted):
            self.experiment = at.experiment()
            self.experiment["meta"]["duration_s"] = at.elapsed_s
            ctx.request_stop("experiment ended")


def make_experiment(params: dict[str, Any], where: str, build: Any) -> ExperimentRun:
    """The registered factory of ``experiment`` (see :data:`EXPERIMENT_PARAMS`)."""
    p = EXPERIMENT_PARAMS.check(params, where, build.image)
    aw = key_path(where, "autotune")
    at_in = {key: p["autotune"][key] for key in params.get("autotune") or {}}  # given only
    try:
        if p["classic"]:
            at_in.pop("design", None)
            at_in.pop("gamma", None)
            tuner: RelayExperiment = ClassicRelayAutotuner(**at_in)
        else:
            Design.parse(at_in.get("design", "Rel2Ch2"))
            tuner = Autotuner(**at_in)
    except (TypeError, ValueError) as exc:
        raise fail(aw, str(exc)) from None
    return ExperimentRun(p["pv"], p["cv"], p["u0"], tuner, true_model=p["true_model"])


__all__ = ["BLOCK_ONLY_KEYS", "EXPERIMENT_AUTOTUNE_PARAMS", "EXPERIMENT_PARAMS",
           "ExperimentRun", "make_experiment"]
