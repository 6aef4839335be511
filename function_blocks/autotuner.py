"""The autotuner blocks of Hansson et al., "Next Generation Relay Autotuners" (II-A).

One import point for the blocks, each in its own small module: ``VarianceEstimator``
(noise and drift), ``LowPass`` (switch timing), ``Relay`` (asymmetric, exponential start),
``Chirp`` and the sequencer ``Autotuner`` with its experiment ``Design``.
"""

from function_blocks.chirp import Chirp
from function_blocks.lowpass import LowPass, lowpass_coefficient
from function_blocks.relay import Relay
from function_blocks.sequencer import (
    ABORT,
    CHIRP,
    DONE,
    IDLE,
    NOISE,
    PHASES,
    RELAY,
    Autotuner,
    Design,
)
from function_blocks.variance import VarianceEstimator

__all__ = [
    "ABORT", "CHIRP", "DONE", "IDLE", "NOISE", "PHASES", "RELAY",
    "Autotuner", "Chirp", "Design", "LowPass", "Relay", "VarianceEstimator",
    "lowpass_coefficient",
]
