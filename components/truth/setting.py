"""One honest setting of the truth world: every error source, its magnitude and its origin.

The realistic scenarios (``scenarios/realistic-*.yaml``) differ from the idealised ones only in
the truth: the robot keeps its models (a unicycle of calibrated radius, a static or asymmetric
deadband, white tracker noise). Each :class:`Source` here names the scenario component it lives
in, the parameter values it sets (per needle or per tissue where the physics differs), the
values that switch it off (the idealised truth, for the error budget) and where its magnitude
comes from. Nothing here is fitted to an experiment's outcome unless ``fitted`` says so; the
validation (``tools/validate_against_seed.py``) then predicts every experiment with these values.

Contexts
--------
``needle``: ``lung5dof`` (the 0.68 mm helical 5DOF needle of sections 2.3.3-2.3.5: gelatin
piece-wise, ex vivo 5DOF, in vivo) or ``ch3`` (the 1.24 mm helical needle with a 6DOF coil of
chapter 3 and section 2.3.1: the learned estimators, ex vivo 6DOF).
``tissue``: ``gelatin`` (10 % gelatin), ``exvivo`` (statically inflated porcine lung) or
``invivo`` (the ventilated live pig).
``sensor``: ``5dof`` or ``6dof`` (the coil in the needle tip; 3DOF methods read the 6DOF coil's
position through the fluoroscope model of section 3.7.1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

NEEDLES = ("lung5dof", "ch3")
TISSUES = ("gelatin", "exvivo", "invivo")
SENSORS = ("5dof", "6dof")

# The needle's flexure-tip parameters: the seed's calibration of its physical prototype (Table
# 4.3), with the tissue damping b from the kinked-tip fit on the same data (r = 110 mm) by the
# twin's rule b = c_n r sin(theta_max) (docs/needle-models.md).
TABLE_4_3 = {
    "k_x": 1.0361,
    "k_y": 121.1273,
    "c_n": 2848.1,
    "c_b": 1449.9,
    "c_t": 418.9384,
    "c_p": 0.1176,
}
FLEXURE_B = round(2848.1 * 0.110 * math.sin(math.radians(20.0)), 1)

# Fig 3.4: the band grows from 80 to 150 deg over the 75 mm of the section 3.8.1 insertions.
GROWTH_PER_MM = (150.0 / 80.0 - 1.0) / 75.0
REFERENCE_INSERTION_MM = 35.0


def _band_at_reference(width_at_zero_deg: float) -> float:
    """The static band C_l + C_r at the reference insertion for a plateau width at 0 mm.

    The measured plateau of a reversal is about 0.955 of the static band (the kinetic friction
    lets each slip overshoot; measured with tools/plot_torsion_lag.py)."""
    growth = (1.0 + GROWTH_PER_MM * REFERENCE_INSERTION_MM) / 1.0
    return width_at_zero_deg / 0.955 * growth


_CH3_BAND = _band_at_reference(80.0)
_HELIX_LEFT_SHARE = 217.0 / 246.0


AXIAL_COUPLING = 0.1
"""The contact's weight of the axial speed (fmus/torsion/README.md, helical): the lag at the
steering rate (2 pi rad/s while inserting at 5 mm/s) stays >= 95 % of the static band, and a
10 mm pure insertion releases most (80-85 %) of an edge twist, the release the seed's piece-wise
control exists to avoid (section 2.3.3). Chosen after a gelatin outcome: at 0.02 (release 40 %
a segment) continuous and piece-wise SMC with the EKF came out alike; listed as fitted."""
FRICTION_STD = 0.15
"""Log-std of the per-insertion factor on the torsional friction (assumed; section 3.1.1: the
deadband is "constantly changing")."""

CHANNEL_FRICTION_COEFFICIENT = 0.2
"""mu of the needle on the bronchoscope's working channel (assumed: nitinol on a polymer lining)."""
CHANNEL_BEND_RAD = math.pi
"""Total bend of the bronchoscope along the airways to a peripheral site (assumed: trachea,
main, lobar and segmental bronchi and the tip's deflection, about 180 deg)."""
LUNG_CHANNEL_FACTOR = round(math.exp(CHANNEL_FRICTION_COEFFICIENT * CHANNEL_BEND_RAD), 3)
"""The capstan factor exp(mu Theta) on the working channel's friction in the lung, against the
straight bronchoscope of the gelatin bench (the seed's Fig 3.4 caption names path curvature and
shaft interactions outside the tissue among the lag's causes; section 2.3.2 the endoscope)."""


def torsion_parameters(needle: str, tissue: str = "gelatin") -> dict[str, Any]:
    """The torsion FMU's parameters for a needle of :data:`NEEDLES` in a tissue of
    :data:`TISSUES` (in the lung the bronchoscope bends along the airways: the channel's
    friction grows by :data:`LUNG_CHANNEL_FACTOR`)."""
    if tissue not in TISSUES:
        raise ValueError(f"Expected a tissue in {TISSUES}, got {tissue!r}")
    channel = {"helical.channel_factor": 1.0 if tissue == "gelatin" else LUNG_CHANNEL_FACTOR}
    common = channel | {
        "model": "helical",
        "helical.reference_insertion_mm": REFERENCE_INSERTION_MM,
        "helical.growth_per_mm": GROWTH_PER_MM,
        "helical.kinetic_ratio": 0.9,
        "helical.axial_coupling": AXIAL_COUPLING,
        "helical.frequency_hz": 400.0,
        "helical.damping_ratio": 0.2,
    }
    if needle == "lung5dof":
        return common | {
            "helical.left_deg": 217.0,
            "helical.right_deg": 29.0,
            "helical.contact_radius_mm": 0.34,
        }
    if needle == "ch3":
        return common | {
            "helical.left_deg": round(_HELIX_LEFT_SHARE * _CH3_BAND, 1),
            "helical.right_deg": round((1.0 - _HELIX_LEFT_SHARE) * _CH3_BAND, 1),
            "helical.contact_radius_mm": 0.62,
        }
    raise ValueError(f"Expected a needle in {NEEDLES}, got {needle!r}")


@dataclass(frozen=True)
class Source:
    """One error source of the truth world.

    Attributes
    ----------
    key : str
        Short name (the error budget's row).
    title : str
        What it is.
    component : str
        The scenario component that carries it.
    origin : str
        Where the magnitudes come from.
    fitted : str
        Empty, or the outcome the magnitude was fitted to (gelatin experiments only).
    """

    key: str
    title: str
    component: str
    origin: str
    fitted: str = ""
    values: Mapping[str, str] = field(default_factory=dict)


SOURCES: tuple[Source, ...] = (
    Source(
        "torsion",
        "helical needle torsion: asymmetric band, growing with the inserted length, stick-slip, "
        "windup kept while inserting",
        "torsion",
        "C_l 217 / C_r 29 deg (section 2.3.3) for the lung needle at 35 mm (assumed: the middle "
        "of the 0-70 mm steers); growth 80 -> 150 deg over 75 mm (Fig 3.4), which also sets the "
        "chapter 3 needle's band (80 deg at 0 mm, the same helix's 217:29 split); kinetic/static "
        "0.9 (stick_slip's); axial coupling 0.1: the lag at the steering rate stays >= 95 % of "
        "the quasi-static band (Fig 3.4's plateaus, Reed et al. 2009: > 45 deg at 10 cm) and a "
        "10 mm segment releases 80-85 % of an edge twist (section 2.3.3's release); 15 % "
        "per-insertion spread of the friction (section 3.1.1: 'constantly changing', assumed); "
        "contact radius = needle OD / 2",
        fitted="axial coupling: raised from 0.02 to 0.1 after the gelatin central-finding runs "
        "(continuous against piece-wise SMC with the EKF, seeds 1-20 and 1-6)",
        values={
            "lung5dof": "C_l 217, C_r 29 deg at 35 mm",
            "ch3": f"C_l {torsion_parameters('ch3')['helical.left_deg']}, "
            f"C_r {torsion_parameters('ch3')['helical.right_deg']} deg at 35 mm",
        },
    ),
    Source(
        "friction_spread",
        "the tissue's grip on the needle, another each insertion (the band scaled by a factor)",
        "curvature",
        "15 % log-std per insertion (assumed; section 3.1.1: the deadband 'constantly changing')",
    ),
    Source(
        "channel",
        "the bronchoscope bent along the airways (lung): more friction in its working channel",
        "torsion",
        f"capstan factor exp(mu Theta) = {LUNG_CHANNEL_FACTOR} on the channel's friction (the "
        "band at 0 mm), mu 0.2 and Theta 180 deg assumed; the seed's Fig 3.4 caption names path "
        "curvature and shaft interactions outside the tissue among the lag's causes",
    ),
    Source(
        "needle",
        "flexure-tip needle (eqs 4.9-4.25) instead of the unicycle",
        "needle",
        f"Table 4.3 (the seed's calibration of its physical prototype); b = {FLEXURE_B} N m s/rad "
        "= c_n x 110 mm x sin 20 deg (the kinked-tip fit r = 110 mm on the same data): settled "
        "radius 115 mm in gelatin",
    ),
    Source(
        "curvature",
        "tissue curvature: per insertion, layers and septa along the path, the lung's tighter "
        "radius",
        "curvature",
        "lung: settled radius 65 mm (section 2.2: the helical needle in inflated lung), scale "
        "1.74; per-insertion spread 5 % gelatin, 10 % lung (assumed); lung layers 10 mm, 15 % "
        "(assumed); septa every 10-25 mm (secondary lobules 1-2.5 cm), 1 mm wide, x2 ex vivo "
        "(fluid-filled post mortem, section 2.3.4), x1.5 in vivo (assumed)",
    ),
    Source(
        "tracker_field",
        "NDI Aurora's static volume error (accuracy)",
        "tracker",
        "NDI Aurora planar field generator, cube volume: 5DOF 0.70 mm / 0.20 deg, 6DOF 0.48 mm / "
        "0.30 deg RMS; smooth over 300 mm (assumed); jitter 0.1 mm / 0.2 deg per component (the "
        "seed's filter design, appendix B)",
    ),
    Source(
        "tracker_metal",
        "field distortion near the bronchoscope's tip",
        "tracker",
        "1 mm / 1 deg within 10 mm of the scope tip (14 mm behind the launch: the aiming device's "
        "length), falling with the cube of the distance (a dipole's disturbance): assumed",
    ),
    Source(
        "tracker_timing",
        "tracker latency and dropouts",
        "tracker",
        "one 25 ms frame between the measurement and its output (assumed; the Aurora streams "
        "at 40 Hz, section 2.2.1); 0.5 % of samples dropped (assumed)",
    ),
    Source(
        "launch",
        "the aiming device's launch error (lung)",
        "launch",
        "section 2.3.4: the needle 'does not typically align perfectly with the desired "
        "puncture pose'; 3 deg per tilt component and 1 mm per axis of piercing shift (assumed)",
    ),
    Source(
        "cardiac",
        "cardiac motion (in vivo)",
        "tissue",
        "2 mm at the heart's surface falling by e over 30 mm, the path 20-60 mm from it, 90 bpm "
        "(assumed; lung tumours near the heart move a few mm with the heartbeat, Seppenwoolde et "
        "al. 2002)",
    ),
    Source(
        "scope",
        "the bronchoscope tip breathing with the airway (in vivo)",
        "tissue",
        "half of the tissue's motion at the entry (assumed)",
    ),
    Source(
        "ct_shift",
        "the lung's rigid and non-rigid shift between the CT and the procedure (ICP from 7.3 mm)",
        "scan",
        "the registration model's lung motion (6.5 mm / 4.5 deg rigid, 1.5 mm non-rigid), pinned "
        "so that ICP takes the probe cloud from 7.3 to 3.3 mm RMS as the seed's (Fig 2.12, "
        "section 2.3.5)",
    ),
    Source(
        "ct_volume",
        "CT at another lung volume (in vivo)",
        "tissue",
        "CT at PEEP 5 against the procedure's PEEP 10 (section 2.3.5 swept 0/5/10 and chose 10; "
        "the CT's PEEP is not given: assumed 5): 5 cmH2O x 45 mL/cmH2O = 225 mL, so the CT's "
        "volume above the procedure's PEEP is 525 mL",
    ),
)
"""Every source of the realistic truth world."""


def needle_parameters() -> dict[str, Any]:
    """The needle FMU's parameters (the same needle model for every experiment)."""
    return {"model": "flexure", **TABLE_4_3, "b": FLEXURE_B}


def curvature_parameters(tissue: str) -> dict[str, Any]:
    """:class:`~components.needle.tissue.TissueCurvature`'s parameters in a tissue."""
    if tissue == "gelatin":
        return {"mean_scale": 1.0, "per_insertion_std": 0.05, "friction_std": FRICTION_STD}
    if tissue not in TISSUES:
        raise ValueError(f"Expected a tissue in {TISSUES}, got {tissue!r}")
    return {
        "friction_std": FRICTION_STD,
        "mean_scale": 1.74,
        "per_insertion_std": 0.10,
        "layer_length_mm": 10.0,
        "layer_std": 0.15,
        "septum_spacing_mm": [10.0, 25.0],
        "septum_width_mm": 1.0,
        "septum_factor": 2.0 if tissue == "exvivo" else 1.5,
    }


def tracker_parameters(sensor: str) -> dict[str, Any]:
    """:class:`~components.tracking.distortion.DistortedAuroraTracker`'s parameters."""
    accuracy = {"5dof": (0.70, 0.20), "6dof": (0.48, 0.30)}
    if sensor not in accuracy:
        raise ValueError(f"Expected a sensor in {SENSORS}, got {sensor!r}")
    mm, deg = accuracy[sensor]
    return {
        "sensor": sensor,
        "noise_std_mm": 0.1,
        "noise_std_deg": 0.2,
        "field_error_mm": mm,
        "field_error_deg": deg,
        "field_wavelength_mm": 300.0,
        "metal_error_mm": 1.0,
        "metal_error_deg": 1.0,
        "metal_reference_mm": 10.0,
        "metal_center_mm": [0.0, 0.0, -14.0],
        "dropout_probability": 0.005,
        "latency_frames": 1,
    }


LAUNCH_PARAMETERS = {"launch_tilt_std_deg": 3.0, "piercing_std_mm": 1.0}
""":class:`~components.planning.launch.LaunchJoint`'s parameters (lung experiments)."""

INVIVO_TISSUE_PARAMETERS = {
    "cardiac_amplitude_mm": 2.0,
    "heart_rate_bpm": 90.0,
    "heart_distance_mm": [20.0, 60.0],
    "cardiac_decay_mm": 30.0,
    "scope_follow": 0.5,
    "reference_volume_ml": 525.0,
}
""":class:`~components.lung.cardiac.BeatingTissueCoupling`'s parameters (in vivo)."""


def off_overrides(key: str, needle: str, robot_radius_mm: float) -> dict[str, Any]:
    """The ``--set`` overrides that switch one source off, each in the truth alone; the
    difference it makes is what the error budget calls the source's cost. "Off" is not the
    robot's model for every source; exactly:

    - ``needle``: the unicycle at the robot's calibrated radius (``robot_radius_mm``), but the
      needle FMU still divides that radius by the tissue's ``curvature_scale`` (the curvature
      source, when on, keeps varying it per insertion and along the path);
    - ``torsion``: the truth's own helical band (``helical.left_deg`` / ``right_deg`` at the
      reference insertion) as a pure asymmetric backlash: no stick-slip, no growth with the
      inserted length, no release. It is not the robot's calibrated band;
    - ``curvature``: the tissue scale 1 everywhere (no per-insertion draw, no layers and their
      factors, no septa): the gelatin's curvature, not the robot's calibrated radius;
    - ``channel``: the bronchoscope channel's friction factor 1;
    - ``friction_spread``: no per-insertion friction draw;
    - ``tracker_field``, ``tracker_metal``: those error fields zero (the white noise stays);
      ``tracker_timing``: no latency, no dropouts;
    - ``launch``, ``cardiac``, ``scope``: their magnitudes zero; ``ct_shift``: no lung motion
      since the CT; ``ct_volume``: the CT at the procedure's volume (750 ml)."""
    torsion = torsion_parameters(needle)
    table: dict[str, dict[str, Any]] = {
        "channel": {"torsion.helical.channel_factor": 1.0},
        "torsion": {
            "torsion.model": "asymmetric",
            "torsion.asymmetric.left_deg": torsion["helical.left_deg"],
            "torsion.asymmetric.right_deg": torsion["helical.right_deg"],
        },
        "needle": {"needle.model": "unicycle", "needle.radius_mm": robot_radius_mm},
        "friction_spread": {"curvature.friction_std": 0.0},
        "curvature": {
            "curvature.mean_scale": 1.0,
            "curvature.per_insertion_std": 0.0,
            "curvature.layer_length_mm": 0.0,
            "curvature.layer_std": 0.0,
            "curvature.septum_spacing_mm": [0.0, 0.0],
        },
        "tracker_field": {"tracker.field_error_mm": 0.0, "tracker.field_error_deg": 0.0},
        "tracker_metal": {"tracker.metal_error_mm": 0.0, "tracker.metal_error_deg": 0.0},
        "tracker_timing": {"tracker.latency_frames": 0, "tracker.dropout_probability": 0.0},
        "launch": {"launch.launch_tilt_std_deg": 0.0, "launch.piercing_std_mm": 0.0},
        "cardiac": {"tissue.cardiac_amplitude_mm": 0.0},
        "scope": {"tissue.scope_follow": 0.0},
        "ct_shift": {"scan.lung_motion": False},
        "ct_volume": {"tissue.reference_volume_ml": 750.0},
    }
    if key not in table:
        raise ValueError(f"Expected a source in {', '.join(table)}, got {key!r}")
    return table[key]
