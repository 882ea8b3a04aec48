"""aerotool: hybrid force/motion control of a quadrotor carrying a tool (the top layer: CLI)."""

__version__ = "0.1.0"
