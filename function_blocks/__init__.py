"""Function blocks in IEC 61131-3 Structured-Text style: the base, the IEC standard
blocks, the PID, and the autotuner blocks of Hansson et al. Depends on nothing else of ours."""

from function_blocks.base import FunctionBlock, Var
from function_blocks.pid import AUTO, MANUAL, PID, TRACKING, TUNING
from function_blocks.standard import CTD, CTU, CTUD, F_TRIG, R_TRIG, RS, SR, TOF, TON, TP

__all__ = [
    "FunctionBlock", "Var", "PID", "MANUAL", "AUTO", "TRACKING", "TUNING",
    "TON", "TOF", "TP", "R_TRIG", "F_TRIG", "CTU", "CTD", "CTUD", "SR", "RS",
]
