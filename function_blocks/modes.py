"""The named states the blocks share with the rest of the product: PID modes, sequencer
phases and the PID's fault action.

``StrEnum`` members *are* strings: ``PIDMode.AUTO == "AUTO"``, ``f"{Phase.RELAY}"`` is
``"RELAY"`` and JSON writes them as plain strings, so code and files that use the string
values keep working.  The order of the members is fixed: the CAN protocol sends a phase or
a mode as its index (``list(Phase).index(phase)``), so a new member goes at the end.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["FaultAction", "PIDMode", "Phase"]


class PIDMode(StrEnum):
    """Operating mode of the PID block (``mode_req`` in, ``mode`` out)."""

    MANUAL = "MANUAL"      # u = u_man, the operator's value
    AUTO = "AUTO"          # the control law
    TRACKING = "TRACKING"  # u = u_track, an external source (e.g. a backup controller)
    TUNING = "TUNING"      # u = u_track, driven by the autotuner's experiment


class Phase(StrEnum):
    """Phase of the autotuner's experiment sequencer."""

    IDLE = "IDLE"
    NOISE = "NOISE"
    RELAY = "RELAY"
    CHIRP = "CHIRP"
    DONE = "DONE"
    ABORT = "ABORT"


class FaultAction(StrEnum):
    """What the PID does with its output while its inputs are bad (in AUTO)."""

    HOLD = "hold"  # keep the last u
    SAFE = "safe"  # go to u_safe (clamped to the limits)
