"""One exception root per package: what a package raises on purpose can be caught as one."""

from __future__ import annotations


def test_the_runtime_errors_share_one_root_and_stay_value_errors() -> None:
    from plc_runtime import PlcRuntimeError
    from plc_runtime.config.loader import YAMLLimitError
    from plc_runtime.config.schema import ConfigError
    from plc_runtime.io.can.codec import FrameError

    for exc in (ConfigError, YAMLLimitError, FrameError):
        assert issubclass(exc, PlcRuntimeError) and issubclass(exc, ValueError), exc


def test_the_identification_errors_share_one_root() -> None:
    from identification import IdentificationError
    from identification.errors import JobError, LogError

    for exc in (LogError, JobError):
        assert issubclass(exc, IdentificationError), exc
