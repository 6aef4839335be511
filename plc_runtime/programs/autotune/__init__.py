"""The autotune programs: the commissioning session and the single experiment.

Registered types ``autotune_session`` (:class:`AutotuneSession`, the product's main job:
validate the old parameters, autotune, identify, apply, validate the new ones, compare
with the classic relay autotuner) and ``experiment`` (:class:`ExperimentRun`: one
experiment, then the run stops; the batch's and ``autotune()``'s program). Their keys are
declared in ``config.py`` and ``experiment.py`` (docs/CONFIGURATION.md).

Modules: ``steps`` (the session's steps, a StrEnum, and its plan), ``session`` (the
program), ``experiment_step`` (AUTOTUNE), ``apply_step`` (IDENTIFY, CONFIRM),
``validation`` (one validation window, IAE), ``report`` (the findings, result.json's
content), ``faceplate`` (the HMI's view and commands), ``params`` (the checked
parameters), ``config`` (the declarations and the factory), ``handoff`` (jobs to the
identification worker), ``experiment`` (the ``experiment`` program).
"""

from __future__ import annotations

from plc_runtime.programs.autotune.config import (
    AUTOTUNE_PARAMS,
    LOG_PARAMS,
    PID_PARAMS,
    SESSION_PARAMS,
    UNITS_PARAMS,
    VALIDATION_PARAMS,
    make_autotune_session,
)
from plc_runtime.programs.autotune.experiment import (
    EXPERIMENT_AUTOTUNE_PARAMS,
    EXPERIMENT_PARAMS,
    ExperimentRun,
    make_experiment,
)
from plc_runtime.programs.autotune.handoff import identify_job
from plc_runtime.programs.autotune.params import SessionParams
from plc_runtime.programs.autotune.session import AutotuneSession
from plc_runtime.programs.autotune.steps import (
    AUTOTUNE,
    CONFIRM,
    FINISH,
    IDENTIFY,
    SETTLE,
    VALIDATE,
    WAIT,
    Step,
)
from plc_runtime.programs.autotune.validation import Validation

__all__ = ["Step", "SETTLE", "VALIDATE", "WAIT", "AUTOTUNE", "IDENTIFY", "CONFIRM", "FINISH",
           "identify_job", "Validation", "AutotuneSession", "SessionParams", "PID_PARAMS",
           "AUTOTUNE_PARAMS", "VALIDATION_PARAMS", "UNITS_PARAMS", "LOG_PARAMS",
           "SESSION_PARAMS", "make_autotune_session", "EXPERIMENT_PARAMS",
           "EXPERIMENT_AUTOTUNE_PARAMS", "ExperimentRun", "make_experiment"]
