"""Function blocks in IEC 61131-3 Structured-Text style: the base, the IEC standard
blocks, and the autotuner blocks of Hansson et al. Depends on nothing else of ours."""

from function_blocks.base import FunctionBlock, Var

__all__ = ["FunctionBlock", "Var"]
