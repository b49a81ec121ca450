"""The one exception base shared by every goalswap package."""


class GoalswapError(Exception):
    """Base of every error goalswap raises on purpose; the CLI prints these without a traceback."""
