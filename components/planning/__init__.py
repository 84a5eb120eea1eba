"""Planning: targets and the needle's reachable workspace."""

from components.planning.workspace import (
    TargetSource,
    in_reachable_workspace,
    lateral_reach_mm,
    sample_reachable_target,
)

__all__ = ["TargetSource", "in_reachable_workspace", "lateral_reach_mm", "sample_reachable_target"]
