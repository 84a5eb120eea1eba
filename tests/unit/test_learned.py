"""The learned estimators: datasets, features, networks, training, services and evaluation,
on tiny twin-made datasets (a few short steers) and the shipped models."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from components.estimators.learned.dataset import (
    DatasetError,
    load_split,
    make_dataset,
    read_manifest,
)
from components.estimators.learned.features import (
    AXANGNET_FEATURES,
    QUATNET3D_FEATURES,
    roll_about_axis,
)
from components.estimators.learned.models import (
    MODELS_DIR,
    ModelError,
    chordal_loss,
    load_model,
    quaternion_layer,
    symmetric_from_theta,
)
from components.estimators.learned.services import AxangNetEstimator, QuatNet3DEstimator
from components.estimators.learned.train import TrainOptions, axangnet_arrays, train_model
from components.rotations import join_pose, quat_about_z, quat_from_z_axis, quat_multiply
from twin.core.component import ComponentContext

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "gelatin-dataset.yaml"
SHORT = {"target": {"insertion_mm": [10.0, 14.0]}}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, built_fmus) -> Path:
    """Four short steers (10-14 mm), split 2 / 1 / 1."""
    out = tmp_path_factory.mktemp("dataset")
    make_dataset(SCENARIO, out, seed=7, sizes=(2, 1, 1), overrides=SHORT, jobs=2)
    return out


@pytest.fixture(scope="module")
def tiny_models(tiny, tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("models")
    ax = TrainOptions(seed=3, epochs=2, members=2)
    train_model("axangnet", tiny, out / "ax", ax)
    train_model("quatnet3d", tiny, out / "q", TrainOptions(seed=3, epochs=2))
    return {"axangnet": out / "ax.pt", "quatnet3d": out / "q.pt"}


def test_dataset_manifest_splits_and_warmup(tiny):
    manifest = read_manifest(tiny)
    assert manifest["sizes"] == {"train": 2, "val": 1, "test": 1}
    assert manifest["scenario_text"] == SCENARIO.read_text(encoding="utf-8")
    seeds = sorted(s for split in manifest["splits"].values() for s in split["seeds"])
    assert seeds == [7000, 7001, 7002, 7003]
    train = load_split(tiny, "train")
    assert len(train) == 2
    for rows in train.steers():
        phase = rows[:, 0]
        # The timer's 50th step ends the warm-up: the components after it in that instant (the
        # probe, the setpoint generator) already see the steer, so 49 rows are at rest.
        assert np.all(phase[:49] == 1.0) and np.all(phase[49:] == 2.0)
        insertion = rows[:, train.samples.shape[1] - 2]
        assert np.all(insertion[:49] == 0.0) and 0.0 < insertion[49] < 0.1
        assert insertion[-1] >= 9.0


def test_dataset_is_deterministic_and_resumes(tiny, tmp_path):
    again = make_dataset(SCENARIO, tmp_path, seed=7, sizes=(2, 1, 1), overrides=SHORT, jobs=2)
    assert again["dataset_hash"] == read_manifest(tiny)["dataset_hash"]
    # A second call finds every steer in progress.jsonl and runs none.
    lines = (tmp_path / "campaign" / "out" / "progress.jsonl").read_text().splitlines()
    make_dataset(SCENARIO, tmp_path, seed=7, sizes=(2, 1, 1), overrides=SHORT, jobs=2)
    assert (tmp_path / "campaign" / "out" / "progress.jsonl").read_text().splitlines() == lines


def test_dataset_errors_name_what_was_expected(tmp_path):
    with pytest.raises(DatasetError, match="dataset.json: expected a dataset manifest"):
        read_manifest(tmp_path)
    with pytest.raises(DatasetError, match="expected a component 'probe'"):
        make_dataset(ROOT / "scenarios" / "gelatin-6dof-smc.yaml", tmp_path, sizes=(1, 1, 1))


def test_roll_about_axis_rebuilds_the_orientation():
    quats = Rotation.random(200, random_state=4).as_quat()
    theta = roll_about_axis(quats)
    axes = Rotation.from_quat(quats).apply([0.0, 0.0, 1.0])
    rebuilt = quat_multiply(quat_from_z_axis(axes), quat_about_z(theta))
    angle = (Rotation.from_quat(rebuilt).inv() * Rotation.from_quat(quats)).magnitude()
    assert np.max(angle) < 1e-9


def test_quaternion_layer_and_chordal_loss():
    q = torch.tensor(Rotation.random(1, random_state=1).as_quat()[0], dtype=torch.float64)
    # A = I - q q^T + 2 q' q'^T-like: q is the eigenvector of the smallest eigenvalue (0)
    a = torch.eye(4, dtype=torch.float64) - torch.outer(q, q)
    rows, cols = torch.triu_indices(4, 4)
    theta = a[rows, cols]
    assert torch.allclose(symmetric_from_theta(theta), a)
    quat, gap = quaternion_layer(theta)
    assert min(torch.norm(quat - q), torch.norm(quat + q)) < 1e-9
    assert float(gap) == pytest.approx(1.0)
    # eq 3.10 is sign-invariant and zero at the truth; 90 deg apart: d^2 = 2 - sqrt 2
    assert float(chordal_loss(quat, q)) == pytest.approx(0.0, abs=1e-12)
    assert float(chordal_loss(-quat, q)) == pytest.approx(0.0, abs=1e-12)
    r = torch.tensor(Rotation.from_rotvec([0, 0, math.pi / 2]).as_quat())
    ident = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    d2 = 2 - math.sqrt(2)
    assert float(chordal_loss(r, ident)) == pytest.approx(2 * d2 * (4 - d2))


def test_training_is_deterministic(tiny, tiny_models, tmp_path):
    again = train_model(
        "axangnet", tiny, tmp_path / "ax", TrainOptions(seed=3, epochs=2, members=2)
    )
    first = torch.load(tiny_models["axangnet"], weights_only=True)["members"]
    second = torch.load(tmp_path / "ax.pt", weights_only=True)["members"]
    for a, b in zip(first, second, strict=True):
        for key in a:
            assert torch.equal(a[key], b[key]), key
    meta = json.loads(tiny_models["axangnet"].with_suffix(".json").read_text())
    assert meta["dataset"]["hash"] == read_manifest(tiny)["dataset_hash"]
    assert meta["training"]["final_val_loss"] == again["training"]["final_val_loss"]
    assert meta["scaling"]["scale"][3:] == [1.0] * 5
    assert meta["code_version"]


@pytest.mark.parametrize("kind", ["axangnet", "quatnet3d"])
def test_streaming_steps_match_the_whole_sequence(kind, tiny, tiny_models):
    model = load_model(tiny_models[kind])
    rows = load_split(tiny, "test").steer(0)
    if kind == "axangnet":
        x, _ = axangnet_arrays(rows)
        key = "theta_rad"
    else:
        from components.estimators.learned.train import quatnet3d_arrays

        x, _ = quatnet3d_arrays(rows)
        key = "quat"
    whole = model.predict_sequence(x)[key]
    model.reset()
    steps = np.concatenate([model.step(row)[key] for row in x])
    assert np.max(np.abs(steps - whole)) < 1e-5


def _service(cls, **params):
    ctx = ComponentContext("est", 0)
    component = cls("est", 25_000_000, params, ctx)
    component.initialize(0)
    ctx.phase = "steer"
    return component


def _inputs(pose, base_roll=0.3, dof=5.0):
    return {
        "measured_tip2em": np.asarray(pose, dtype=float),
        "status": np.array([0.1, 1.0, dof]),
        "insertion_mm": np.array([5.0]),
        "base_roll_rad": np.array([base_roll]),
    }


def test_axangnet_service_is_roll_blind():
    """Turning the 5DOF measurement about its own axis changes nothing the service reports."""
    axis_quat = Rotation.from_rotvec([0.2, -0.1, 0.0]).as_quat()
    outputs = []
    for roll in (0.0, 1.0, -2.5):
        service = _service(AxangNetEstimator)
        measured = quat_multiply(axis_quat, quat_about_z(roll))
        for k in range(5):
            out = service.step(k, _inputs(join_pose([0.0, 0.1 * k, 1.0 * k], measured)))
        outputs.append(np.concatenate([out["estimated_tip2em"], out["uncertainty"]]))
    assert np.array_equal(outputs[0], outputs[1]) and np.array_equal(outputs[0], outputs[2])


def test_services_reject_a_model_of_the_other_kind():
    with pytest.raises(ValueError, match="est.model: expected a quatnet3d model, got axangnet"):
        QuatNet3DEstimator("est", 25_000_000, {"model": "axangnet"}, ComponentContext("est", 0))


@pytest.mark.parametrize("kind", ["axangnet", "quatnet3d"])
def test_shipped_models_fit_the_current_feature_layout(kind):
    path = MODELS_DIR / f"{kind}.pt"
    assert path.stat().st_size < 1_000_000
    meta = json.loads(path.with_suffix(".json").read_text())
    features = AXANGNET_FEATURES if kind == "axangnet" else QUATNET3D_FEATURES
    assert tuple(meta["features"]) == features
    model = load_model(kind)  # checks the layout, the scaling length and the weights' shapes
    out = model.predict_sequence(np.zeros((3, len(features))))
    assert all(np.all(np.isfinite(v)) for v in out.values())
    if kind == "axangnet":
        assert len(model.networks) == 10


def test_a_model_of_another_layout_is_refused(tmp_path):
    meta = json.loads((MODELS_DIR / "axangnet.json").read_text())
    meta["features"] = meta["features"][:-1]
    (tmp_path / "old.json").write_text(json.dumps(meta))
    (tmp_path / "old.pt").write_bytes((MODELS_DIR / "axangnet.pt").read_bytes())
    with pytest.raises(ModelError, match="old.json: its features .* retrain with twin train"):
        load_model(tmp_path / "old.pt")


def test_ensemble_band_widens_out_of_distribution(tiny):
    """The shipped ensemble's spread grows when the inputs leave the training distribution
    (the tip 150 mm away from where any training steer went)."""
    model = load_model("axangnet")
    x, _ = axangnet_arrays(load_split(tiny, "test").steer(0))
    inside = model.predict_sequence(x)["theta_std_rad"]
    shifted = x.copy()
    shifted[:, :3] += np.array([150.0, -150.0, 150.0])
    outside = model.predict_sequence(shifted)["theta_std_rad"]
    assert np.mean(outside) > 2.0 * np.mean(inside)


def test_evaluate_json_last_line(tiny, tiny_models, capsys):
    from twin.cli import main

    assert main(["evaluate", str(tiny_models["quatnet3d"]), "--dataset", str(tiny), "--json"]) == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["n_steers"] == 1 and last["kind"] == "quatnet3d"
    assert math.isfinite(last["mean_angular_error_deg"])
    assert {"rigid", "lookup", "ekf", "fd10", "fd20"} <= set(last["methods"])


def test_mc_dropout_service_spreads_and_repeats():
    """MC-dropout (the ensemble's alternative): a spread above zero, the same for the same seed."""
    runs = []
    for _ in range(2):
        service = _service(AxangNetEstimator, uncertainty="mc_dropout", mc_samples=8)
        for k in range(5):
            pose = join_pose([0.0, 0.1 * k, 1.0 * k], [0.0, 0.0, 0.0, 1.0])
            out = service.step(k, _inputs(pose, base_roll=0.1 * k))
        runs.append(np.asarray(out["uncertainty"]))
    assert runs[0][1] > 0.0
    assert np.array_equal(runs[0], runs[1])


def test_uncertainty_calibration_makes_the_band_cover_its_target_share(tiny, tiny_models, tmp_path):
    """Scaled on a split, the ensemble's 2-sigma band covers the target share of that split's
    steps (95 %), the scale is stored in the model's metadata and used on load."""
    import shutil

    from components.estimators.learned.evaluate import calibrate_uncertainty, evaluate

    for suffix in (".pt", ".json"):
        shutil.copy(tiny_models["axangnet"].with_suffix(suffix), tmp_path / f"ax{suffix}")
    model = tmp_path / "ax.pt"
    raw = evaluate(model, tiny, "val", baselines=False)["uncertainty"]["ensemble"]
    calibration = calibrate_uncertainty(model, tiny, "val", target_coverage=0.95)
    assert calibration["raw_coverage_2sigma"] == pytest.approx(raw["coverage_2sigma"])
    assert load_model(model).std_scale == calibration["std_scale"] > 0.0
    scaled = evaluate(model, tiny, "val", baselines=False)["uncertainty"]["ensemble"]
    assert scaled["coverage_2sigma"] == pytest.approx(0.95, abs=0.01)
    assert scaled["mean_std_deg"] == pytest.approx(raw["mean_std_deg"] * calibration["std_scale"])
    # calibrating again starts from the raw spread: the same scale
    assert calibrate_uncertainty(model, tiny, "val")["std_scale"] == calibration["std_scale"]
