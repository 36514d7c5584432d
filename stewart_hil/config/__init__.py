"""Configuration: defaults from config/, a user file merged over them, --set overrides."""

from stewart_hil.config.loader import (
    Config,
    config_dir,
    load_config,
    load_yaml_file,
    parse_set,
)

__all__ = ["Config", "config_dir", "load_config", "load_yaml_file", "parse_set"]
