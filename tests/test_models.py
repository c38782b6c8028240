"""SDF models resolve through package://coopft_drake/... from any directory and from a wheel."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from coopft_drake.plant import models

ROOT = Path(__file__).resolve().parents[1]

PARSE_ALL = """
import sys
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
import coopft_drake
from coopft_drake.plant import models
plant = MultibodyPlant(0.001)
parser = Parser(plant)
models.add_package_paths(parser.package_map())
parser.AddModels(url=models.ARM_URL)
parser.AddModels(url=models.WRIST_SENSOR_URL)
parser.AddModels(url=models.LOAD_URL)
plant.Finalize()
print(coopft_drake.__file__)
print(plant.num_positions(), plant.num_actuators(), plant.GetBodyByName("link3").default_mass())
"""


def test_models_parse_with_package_urls():
    plant = MultibodyPlant(0.001)
    parser = Parser(plant)
    models.add_package_paths(parser.package_map())
    (arm,) = parser.AddModels(url=models.ARM_URL)
    plant.Finalize()
    masses = [plant.GetBodyByName(f"link{k}", arm).default_mass() for k in (1, 2, 3)]
    assert masses == [0.85, 0.85, 0.625]
    j = plant.GetJointByName("joint2", arm)
    assert j.default_damping() == 0.02 and j.position_upper_limit() == 2.6
    assert [plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices()] == [5.0, 5.0, 2.5]


def test_load_mass_rescales_inertia():
    text = models.load_sdf_with_mass(models.models_root() / "sdf" / "load.sdf", 0.025)
    plant = MultibodyPlant(0.001)
    (inst,) = Parser(plant).AddModelsFromString(text, "sdf")
    plant.Finalize()
    body = plant.GetBodyByName("load", inst)
    assert body.default_mass() == 0.025
    assert abs(body.default_rotational_inertia().get_moments()[2] - 0.00156 * 0.025 / 0.45) < 1e-12


def test_package_urls_work_from_another_directory(tmp_path):
    r = subprocess.run([sys.executable, "-c", PARSE_ALL], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert r.stdout.split()[1:4] == ["24", "3", "0.625"]  # 3 joints + free base, sensor, load (7 each)


def test_package_urls_work_from_an_installed_wheel(tmp_path):
    wheel_dir, site = tmp_path / "wheel", tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", str(ROOT), "-w", str(wheel_dir)],
        check=True,
        capture_output=True,
    )
    (wheel,) = wheel_dir.glob("coopft_drake-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for f in ("coopft_drake/models/package.xml", "coopft_drake/models/sdf/uarm2.sdf", "coopft_drake/models/sdf/load.sdf"):
        assert f in names
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(wheel)], check=True)
    env = dict(os.environ, PYTHONPATH=str(site))
    r = subprocess.run([sys.executable, "-c", PARSE_ALL], cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
    lines = r.stdout.split("\n")
    assert lines[0].startswith(str(site))  # the wheel's copy, not the source tree
    assert lines[1].split() == ["24", "3", "0.625"]


def _arm_facts(plant, arm):
    bodies = [plant.GetBodyByName(f"link{k}", arm) for k in (1, 2, 3)]
    joints = [plant.GetJointByName(f"joint{k}", arm) for k in (1, 2, 3)]
    return (
        [b.default_mass() for b in bodies],
        [tuple(b.default_com()) for b in bodies],
        [tuple(b.default_rotational_inertia().get_moments()) for b in bodies],
        [(j.position_lower_limit(), j.position_upper_limit(), j.default_damping()) for j in joints],
        [plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices()],
    )


def test_text_parse_equals_file_parse():
    """The builder parses the SDF text (36x faster than from the file in drake 1.51): same model."""
    facts = []
    for use_text in (False, True):
        plant = MultibodyPlant(0.001)
        parser = Parser(plant)
        models.add_package_paths(parser.package_map())
        if use_text:
            (arm,) = parser.AddModelsFromString(models.model_text(parser.package_map(), models.ARM_URL), "sdf")
        else:
            (arm,) = parser.AddModels(url=models.ARM_URL)
        plant.Finalize()
        facts.append(_arm_facts(plant, arm))
    assert facts[0] == facts[1]


def test_unparsable_model_names_the_file(tmp_path, monkeypatch):
    import pytest
    from pydrake.systems.framework import DiagramBuilder

    from coopft_drake.plant import cooperative
    from coopft_drake.scenario import PlantConfig

    bad = tmp_path / "uarm2.sdf"
    bad.write_text("<sdf version='1.9'><model name='x'><link name='a'><inertial><mass>oops</mass></inertial></link>")
    monkeypatch.setattr(cooperative, "model_text", lambda pm, url: bad.read_text())
    with pytest.raises(models.ModelFileError, match="uarm2.sdf"):
        cooperative.add_cooperative_plant(DiagramBuilder(), PlantConfig())


def test_every_package_directory_is_installed():
    """pyproject lists packages explicitly: a new sub-package left out would be missing from the wheel."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {
        ".".join(d.relative_to(ROOT).parts)
        for d in [ROOT / "coopft_drake", *(ROOT / "coopft_drake").rglob("*")]
        if d.is_dir() and d.name != "__pycache__" and any(d.glob("*.py"))
    }
    assert found <= listed, f"not in pyproject [tool.setuptools] packages: {sorted(found - listed)}"
