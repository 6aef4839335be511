"""Function blocks in IEC 61131-3 Structured-Text style: the base, the IEC standard
blocks, the PID, and the autotuner blocks of Hansson et al. Depends on nothing else of ours.

The autotuner's blocks (``Autotuner``, ``Relay``, ...) are in ``function_blocks.autotuner``;
the shared mode and phase names in ``function_blocks.modes``.
"""

from function_blocks.base import FunctionBlock, Var, var_input, var_internal, var_output
from function_blocks.modes import FaultAction, Phase, PIDMode
from function_blocks.pid import AUTO, MANUAL, PID, TRACKING, TUNING
from function_blocks.standard import CTD, CTU, CTUD, F_TRIG, R_TRIG, RS, SR, TOF, TON, TP

__all__ = [
    "FunctionBlock", "Var", "var_input", "var_output", "var_internal",
    "PIDMode", "Phase", "FaultAction",
    "PID", "MANUAL", "AUTO", "TRACKING", "TUNING",
    "TON", "TOF", "TP", "R_TRIG", "F_TRIG", "CTU", "CTD", "CTUD", "SR", "RS",
]
