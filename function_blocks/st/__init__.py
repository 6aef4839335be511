"""IEC 61131-3 Structured Text: the shipped .st sources and their compiler.

``compile_files([...])`` / ``compile_source(text)`` parse ST with blark and return the
compiled POUs (``FunctionBlock`` subclasses for FUNCTION_BLOCK and PROGRAM, Python
functions for FUNCTION); ``check_file(path)`` reports syntax and support errors;
``library()`` is the shipped autotuner library (``sources/*.st``, package data) compiled.
See docs/ST.md.
"""

from function_blocks.st.cache import (
    CompiledUnit,
    check_file,
    compile_files,
    compile_source,
    library,
    library_block,
    library_files,
)
from function_blocks.st.errors import STError, STRuntimeError

__all__ = [
    "CompiledUnit", "STError", "STRuntimeError", "check_file", "compile_files",
    "compile_source", "library", "library_block", "library_files",
]
