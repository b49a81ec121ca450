"""The paper's mathematics, pure and vectorised over a leading agent axis.

No sockets, clocks, asyncio or zenoh here: time is an argument.
"""

from agent.core.assignment import (
    CRITERIA,
    SwapRecord,
    assumption6,
    comm_adjacency,
    evaluate_pair,
    select_swaps,
)
from agent.core.control import backstepping, error_surfaces, lyapunov_v, lyapunov_v_i
from agent.core.estimator import LeaderEstimator, estimator_rhs, propagate
from agent.core.leader import LeaderTrajectory
from agent.core.lyapunov import closed_loop_matrix, cost_to_go, error_trajectory, lyapunov_p
from agent.core.slots import SlotGraph, SlotView

__all__ = [
    "CRITERIA", "LeaderEstimator", "LeaderTrajectory", "SlotGraph", "SlotView", "SwapRecord",
    "assumption6", "backstepping", "closed_loop_matrix", "comm_adjacency", "cost_to_go",
    "error_surfaces", "error_trajectory", "estimator_rhs", "evaluate_pair", "lyapunov_p",
    "lyapunov_v", "lyapunov_v_i", "propagate", "select_swaps",
]
