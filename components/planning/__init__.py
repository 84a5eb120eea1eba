"""Planning: targets, the needle's reachable workspace, the aiming device and the needle planner."""

from components.planning.aiming import (
    AimCommand,
    AimingDevice,
    aim_at_point,
    aim_direction,
    flexion_from_tendon,
    launch_pose,
    tendon_displacement_mm,
)
from components.planning.anatomy import Capsules, SyntheticLung, capsule_chain, make_synthetic_lung
from components.planning.planner import (
    AimReach,
    ArcSegment,
    NeedleLimits,
    NeedlePlanner,
    PlannerConfig,
    PlanResult,
    Trajectory,
    check_trajectory,
    in_trumpet,
    reachable_with_aiming,
    replan_waypoints,
    tangent_arcs,
)
from components.planning.workspace import (
    TargetSource,
    in_reachable_workspace,
    lateral_reach_mm,
    sample_reachable_target,
)

__all__ = [
    "AimCommand",
    "AimReach",
    "AimingDevice",
    "ArcSegment",
    "Capsules",
    "NeedleLimits",
    "NeedlePlanner",
    "PlanResult",
    "PlannerConfig",
    "SyntheticLung",
    "TargetSource",
    "Trajectory",
    "aim_at_point",
    "aim_direction",
    "capsule_chain",
    "check_trajectory",
    "flexion_from_tendon",
    "in_reachable_workspace",
    "in_trumpet",
    "lateral_reach_mm",
    "launch_pose",
    "make_synthetic_lung",
    "reachable_with_aiming",
    "replan_waypoints",
    "sample_reachable_target",
    "tangent_arcs",
    "tendon_displacement_mm",
]
