"""Bridge between spsp force commands and real holonomic robots driven by cmd_vel."""

__version__ = "0.1.0"
