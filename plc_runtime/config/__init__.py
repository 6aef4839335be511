"""The configuration: YAML loading and validation (``schema``) and the registry of program
and driver types (``registry``)."""

from plc_runtime.config.schema import Config, ConfigError, load_config, parse_config

__all__ = ["Config", "ConfigError", "load_config", "parse_config"]
