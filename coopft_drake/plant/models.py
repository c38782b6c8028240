"""Where the SDF models live and how Drake finds them.

The files sit in the repository's ``models/`` directory, which the wheel installs as the data package
``coopft_drake.models`` (see ``pyproject.toml``). Drake resolves ``package://coopft_drake/sdf/<file>``
through :func:`add_package_paths`, so the URIs work from any working directory, from a source checkout
and from an installed wheel.
"""

from __future__ import annotations

import importlib.resources
import xml.etree.ElementTree as ET
from pathlib import Path

from pydrake.multibody.parsing import PackageMap

PACKAGE_NAME = "coopft_drake"
ARM_URL = "package://coopft_drake/sdf/uarm2.sdf"
WRIST_SENSOR_URL = "package://coopft_drake/sdf/wrist_ft_sensor.sdf"
LOAD_URL = "package://coopft_drake/sdf/load.sdf"


class ModelFileError(FileNotFoundError):
    """A model file the builder needs is missing or unreadable."""


def models_root() -> Path:
    """The directory holding ``package.xml`` and ``sdf/``."""
    root = Path(str(importlib.resources.files("coopft_drake.models")))
    if not (root / "package.xml").is_file():
        raise ModelFileError(f"coopft_drake model package not found: {root / 'package.xml'} is missing")
    return root


def add_package_paths(package_map: PackageMap) -> None:
    """Registers the ``coopft_drake`` package with a Drake ``PackageMap`` (idempotent)."""
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(models_root() / "package.xml"))


def resolve_model_url(package_map: PackageMap, url: str) -> Path:
    """The file behind a ``package://`` URL, with a clear error if it does not exist."""
    add_package_paths(package_map)
    try:
        path = Path(package_map.ResolveUrl(url))
    except RuntimeError as e:
        raise ModelFileError(f"cannot resolve model {url}: {e}") from None
    if not path.is_file():
        raise ModelFileError(f"model file for {url} not found at {path}")
    return path


def model_text(package_map: PackageMap, url: str) -> str:
    """The SDF text behind a ``package://`` URL.

    The builder parses models from this text (``Parser.AddModelsFromString``): parsing from a file has a
    large fixed cost per call (docs/benchmarks.md), and every run builds its plant anew. Our models
    reference no other files, so both give the same plant (tests/test_models.py checks it).
    """
    path = resolve_model_url(package_map, url)
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ModelFileError(f"cannot read model {url} at {path}: {e}") from None


def load_inertia_terms(path: Path) -> tuple:
    """(mass, [ixx, iyy, izz, ixy, ixz, iyz]) of the load SDF's link, whose centre of mass must be at the
    link origin (no inertial pose; ModelFileError otherwise)."""
    try:
        inertial = ET.parse(path).getroot().find("./model/link/inertial")
        pose = (inertial.findtext("pose") or "0 0 0 0 0 0").split()
        if any(float(v) != 0.0 for v in pose):
            raise ValueError("its inertial has a pose")
        inertia = inertial.find("inertia")
        terms = [float(inertia.findtext(k) or 0.0) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")]
        return float(inertial.findtext("mass")), terms
    except (OSError, ET.ParseError, TypeError, ValueError, AttributeError) as e:
        raise ModelFileError(f"cannot read the inertia of load model {path}: {e}") from None


def load_sdf_with_mass(path: Path, mass: float) -> str:
    """The load SDF text with its mass set to ``mass`` and its inertia rescaled (uniform density)."""
    try:
        tree = ET.parse(path)
    except (OSError, ET.ParseError) as e:
        raise ModelFileError(f"cannot read load model {path}: {e}") from None
    inertial = tree.getroot().find("./model/link/inertial")
    if inertial is None or inertial.find("mass") is None:
        raise ModelFileError(f"load model {path} has no <inertial><mass>")
    mass_el = inertial.find("mass")
    scale = mass / float(mass_el.text)
    mass_el.text = repr(float(mass))
    for el in inertial.find("inertia"):
        el.text = repr(float(el.text) * scale)
    return ET.tostring(tree.getroot(), encoding="unicode")


def arm_link_inertials(text: str, source: str = "the arm model") -> list:
    """[(mass, com_x, izz about the centre of mass)] of links 1-3 in an arm SDF text (``source`` names
    the file in errors)."""
    try:
        root = ET.fromstring(text)
        out = []
        for k in (1, 2, 3):
            inertial = root.find(f"./model/link[@name='link{k}']/inertial")
            if inertial is None:
                raise ModelFileError(f"{source} has no <inertial> for link{k}")
            pose = (inertial.findtext("pose") or "0 0 0 0 0 0").split()
            out.append((float(inertial.findtext("mass")), float(pose[0]), float(inertial.find("inertia").findtext("izz"))))
    except (ET.ParseError, TypeError, ValueError, AttributeError, IndexError) as e:
        raise ModelFileError(f"cannot read the link inertias of {source}: {e}") from None
    return out


def arm_link_ixx(text: str, source: str = "the arm model") -> list:
    """[ixx about the centre of mass] of links 1-3 in an arm SDF text, whose products of inertia must be
    zero (the planar links; ModelFileError naming ``source`` otherwise)."""
    try:
        root = ET.fromstring(text)
        out = []
        for k in (1, 2, 3):
            inertia = root.find(f"./model/link[@name='link{k}']/inertial/inertia")
            if any(float(inertia.findtext(p) or 0.0) != 0.0 for p in ("ixy", "ixz", "iyz")):
                raise ValueError(f"link{k} has products of inertia")
            out.append(float(inertia.findtext("ixx")))
    except (ET.ParseError, TypeError, ValueError, AttributeError) as e:
        raise ModelFileError(f"cannot read the link inertias of {source}: {e}") from None
    return out


def arm_sdf_with_inertials(text: str, inertials) -> str:
    """The arm SDF text with links 1-3 given [(mass, com_x, izz about the centre)] each. The in-plane
    inertia izz is what matters on the air table; iyy follows izz and ixx keeps its ratio to the mass
    (a valid inertia for a slender bar)."""
    root = ET.fromstring(text)
    for k, (mass, com, izz) in zip((1, 2, 3), inertials, strict=True):
        mass, com, izz = float(mass), float(com), float(izz)
        inertial = root.find(f"./model/link[@name='link{k}']/inertial")
        old_mass = float(inertial.findtext("mass"))
        inertial.find("mass").text = repr(float(mass))
        pose = inertial.find("pose")
        if pose is None:
            pose = ET.SubElement(inertial, "pose")
        pose.text = f"{float(com)!r} 0 0 0 0 0"
        inertia = inertial.find("inertia")
        inertia.find("ixx").text = repr(float(inertia.findtext("ixx")) * mass / old_mass)
        inertia.find("iyy").text = repr(float(izz))
        inertia.find("izz").text = repr(float(izz))
    return ET.tostring(root, encoding="unicode")
