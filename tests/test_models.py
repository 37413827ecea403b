"""The generated models: masses and lengths from Winter's table, files up to date."""

from __future__ import annotations

import numpy as np
import pytest

from drake_prosthesis.cli import main
from drake_prosthesis.models import names
from drake_prosthesis.models.anthropometrics import (
    HAT_LENGTH_FRACTION,
    SHANK_LENGTH_FRACTION,
    THIGH_LENGTH_FRACTION,
    read_winter_table,
)
from drake_prosthesis.models.generation import (
    CONFIGS,
    MODELS,
    REPO_MODELS_DIR,
    generate_urdf,
    model_filename,
)
from drake_prosthesis.models.params import ModelParams

P = ModelParams()
H, M = P.subject.height_m, P.subject.mass_kg
WINTER = read_winter_table()


def _body_mass(model, body: str) -> float:
    return model.plant.GetBodyByName(body).default_mass()


def _com_in_body(model, body: str) -> np.ndarray:
    b = model.plant.GetBodyByName(body)
    return b.CalcCenterOfMassInBodyFrame(model.context)


@pytest.mark.parametrize("name", ["full", "full_sim"])
def test_total_mass_is_subject_plus_prosthesis(name, request):
    model = request.getfixturevalue(name)
    total = model.plant.CalcTotalMass(model.context)
    assert total == pytest.approx(M + P.prosthesis.mass_kg, rel=1e-12)


def test_prosthesis_subsystem_mass(sub_sim, sub_full):
    for model in (sub_sim, sub_full):
        assert model.plant.CalcTotalMass(model.context) == pytest.approx(P.prosthesis.mass_kg)


def test_degrees_of_freedom(full, full_sim, sub_full, sub_sim):
    assert (full.nq, full_sim.nq, sub_full.nq, sub_sim.nq) == (12, 10, 5, 4)
    assert full.actuator_names() == ["left_hip", "left_knee", "left_ankle", "right_hip",
                                     "prosthesis_knee", "prosthesis_ankle"]
    assert full_sim.actuator_names() == ["left_hip", "left_knee", "right_hip", "prosthesis_knee"]


def test_segment_masses_match_winter(full):
    assert _body_mass(full, "torso") == pytest.approx(WINTER["HAT"].mass * M)
    assert _body_mass(full, "left_thigh") == pytest.approx(WINTER["Thigh"].mass * M)
    assert _body_mass(full, "left_shank") == pytest.approx(WINTER["Leg"].mass * M)
    assert _body_mass(full, "left_foot") == pytest.approx(WINTER["Foot"].mass * M)
    # The bent-knee tester's folded shank and foot ride with the right thigh.
    folded = (WINTER["Thigh"].mass + WINTER["Leg"].mass + WINTER["Foot"].mass) * M
    assert _body_mass(full, "right_thigh") == pytest.approx(folded)


def test_segment_lengths_and_coms_match_winter(full):
    q = np.zeros(full.nq)
    hip = full.point_position(q, "torso")
    knee = full.point_position(q, "left_shank")
    ankle = full.point_position(q, "left_foot")
    shoulder = full.point_position(q, "shoulder")
    assert np.linalg.norm(hip - knee) == pytest.approx(THIGH_LENGTH_FRACTION * H)
    assert np.linalg.norm(knee - ankle) == pytest.approx(SHANK_LENGTH_FRACTION * H)
    assert np.linalg.norm(shoulder - hip) == pytest.approx(HAT_LENGTH_FRACTION * H)
    # Centre of mass along each segment, from its proximal joint.
    thigh_len, shank_len = THIGH_LENGTH_FRACTION * H, SHANK_LENGTH_FRACTION * H
    assert -_com_in_body(full, "left_thigh")[2] == pytest.approx(
        WINTER["Thigh"].com_proximal * thigh_len)
    assert -_com_in_body(full, "left_shank")[2] == pytest.approx(
        WINTER["Leg"].com_proximal * shank_len)
    assert _com_in_body(full, "torso")[2] == pytest.approx(
        WINTER["HAT"].com_proximal * HAT_LENGTH_FRACTION * H)
    # The prosthetic leg is as long as the human one (knee at the same height).
    assert np.allclose(full.point_position(q, "prosthesis_shank"), knee)
    assert np.allclose(full.point_position(q, "prosthesis_sole"),
                       full.point_position(q, "left_sole"))


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("config", CONFIGS)
def test_committed_models_are_not_stale(model, config):
    committed = (REPO_MODELS_DIR / model_filename(model, config)).read_text()
    assert committed == generate_urdf(ModelParams(), model, config), (
        "models/ is stale: run `drake-prosthesis models`")


def test_models_cli_regenerates_from_a_parameter_file(tmp_path):
    params = tmp_path / "tall.yaml"
    params.write_text("subject: {height_m: 1.9, mass_kg: 90}\n")
    assert main(["models", "--params", str(params), "--out", str(tmp_path / "out")]) == 0
    text = (tmp_path / "out" / "human_prosthesis_sim.urdf").read_text()
    assert "Subject 1.9 m, 90.0 kg" in text
    assert text != generate_urdf(ModelParams(), "human_prosthesis", "sim")


@pytest.mark.parametrize("content, message", [
    ("subject: {heigth_m: 1.8}\n", "unknown key 'subject.heigth_m'"),
    ("prosthesis: {shank_mass_kg: -1}\n", "prosthesis.shank_mass_kg must be positive"),
    ("subject: {mass_kg: 0}\n", "subject.mass_kg must be positive"),
    ("subject: {height_m: tall}\n", "subject"),
    ("colour: red\n", "unknown key 'colour'"),
    ("subject: [1, 2\n", "not valid YAML"),
])
def test_bad_parameter_file_is_one_line_exit_2(tmp_path, capsys, content, message):
    params = tmp_path / "bad.yaml"
    params.write_text(content)
    assert main(["models", "--params", str(params), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_default_parameter_file_holds_the_code_defaults():
    from drake_prosthesis.models.params import DEFAULT_PARAMS_FILE, load_model_params
    assert load_model_params(DEFAULT_PARAMS_FILE) == ModelParams()


def test_the_shared_names_are_the_generated_models_names(full, sub_full):
    """models.names is what generation writes: the interface, base, socket and foot names,
    and the prosthesis prefix splits the actuators into u_r and u_s."""
    for joint in names.INTERFACE_JOINTS + names.PROSTHESIS_JOINTS:
        assert full.has_joint(joint), joint
    for joint in names.BASE_JOINTS + names.PROSTHESIS_JOINTS:
        assert sub_full.has_joint(joint), joint
    for model in (full, sub_full):
        for frame in (names.SOCKET_FRAME, names.PROSTHESIS_FOOT, names.PROSTHESIS_SOLE):
            assert model.plant.HasFrameNamed(frame), frame
    # The interface joints move the socket frame relative to the human's thigh.
    socket_pitch = full.plant.GetJointByName(names.INTERFACE_JOINTS[2])
    assert socket_pitch.child_body().name() == names.SOCKET_FRAME
    u_r, u_s = full.actuator_split()
    actuators = full.actuator_names()
    assert [actuators[i] for i in u_s] == ["prosthesis_knee", "prosthesis_ankle"]
    assert sorted(u_r + u_s) == list(range(len(actuators)))
    assert not any(names.is_prosthesis(actuators[i]) for i in u_r)
