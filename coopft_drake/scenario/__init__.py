"""The scenario: one dataclass tree describing a whole run, loaded with ``yaml_load_typed``.

Every key is optional; the defaults beside each field are the project's documented choices (the key
reference docs/scenario.md is generated from them). Load a file, then apply override text on top (as
drake's ``hardware_sim`` does)::

    scenario = load_scenario(filename="my.yaml", overrides=["plant: {arms: 3}"])

Bad input raises :class:`ScenarioError`, which names the offending field by its dotted path and the
allowed values; the CLI turns it into exit code 2 and one line on stderr. Reading checks the document's
keys and types (loading.check_document); then ``Scenario.validate`` checks the values in one pass, each
config its own fields (``validate(path, scenario)``), the allowed values written beside each field.

YAML is read with YAML 1.2 number rules: ``1e-3`` and ``5E-1`` are numbers (YAML 1.1 would read them as
strings), ``0x10`` is 16, and sexagesimal forms such as ``1:30`` are strings, so a number field refuses
them by name instead of reading 90. Limits (each refused with the field named): a text of at most
MAX_YAML_BYTES, at most MAX_YAML_NODES nodes once aliases are expanded, ``duration`` up to MAX_DURATION,
``plant.arms`` up to MAX_ARMS, ``seed`` below MAX_SEED.

Modules: ``checks`` (ScenarioError, the shared value checks), ``plant`` (the plant, its realism keys and
the profiles), ``control`` (sensors, controller, trajectory), ``fdi`` (FDI settings and method presets),
``faults``, ``link`` (the servo-board LCM link), ``tree`` (the Scenario root) and ``loading`` (YAML
reading, overrides, the shipped scenarios, dumping).
"""

from coopft_drake.scenario.checks import MAX_MESSAGE_VALUE, ScenarioError
from coopft_drake.scenario.control import CONTROLLERS, ControlConfig, SensorConfig, TrajectoryConfig
from coopft_drake.scenario.faults import FAULT_KINDS, SENSOR_FAULT_MODES, FaultConfig, check_fault_overlaps
from coopft_drake.scenario.fdi import (
    DETECTORS,
    FDI_METHOD_PRESETS,
    FDI_METHODS,
    FdiConfig,
    KnownJointFault,
    joint_fault_limit,
    resolve_fdi,
)
from coopft_drake.scenario.link import (
    LCM_URL_FORMS,
    LINK_FAULT_KINDS,
    LINK_MODES,
    LinkConfig,
    LinkFaultConfig,
    check_lcm_url,
)
from coopft_drake.scenario.loading import (
    DEFAULT_SCENARIO_YAML,
    MAX_YAML_BYTES,
    MAX_YAML_NODES,
    check_document,
    default_scenario,
    dump_scenario,
    load_scenario,
    override_paths,
    shipped_scenario_text,
    shipped_scenarios,
)
from coopft_drake.scenario.plant import (
    IDEAL,
    JOINTS_PER_ARM,
    MAX_ARMS,
    PLANT_PROFILES,
    PROFILE_VALUES,
    REALISTIC,
    ActuatorConfig,
    BrakeConfig,
    FrictionConfig,
    LinkInertiaConfig,
    PlantConfig,
    PlantSpreadConfig,
    profile_value,
)
from coopft_drake.scenario.tree import MAX_DURATION, MAX_SEED, RECONFIGURATION_STRATEGIES, Scenario, validate

__all__ = [
    "ActuatorConfig",
    "BrakeConfig",
    "CONTROLLERS",
    "ControlConfig",
    "DEFAULT_SCENARIO_YAML",
    "DETECTORS",
    "FAULT_KINDS",
    "FDI_METHODS",
    "FDI_METHOD_PRESETS",
    "FaultConfig",
    "FdiConfig",
    "FrictionConfig",
    "IDEAL",
    "JOINTS_PER_ARM",
    "LCM_URL_FORMS",
    "LINK_FAULT_KINDS",
    "LINK_MODES",
    "LinkConfig",
    "LinkFaultConfig",
    "LinkInertiaConfig",
    "MAX_ARMS",
    "MAX_DURATION",
    "MAX_MESSAGE_VALUE",
    "MAX_SEED",
    "MAX_YAML_BYTES",
    "MAX_YAML_NODES",
    "PLANT_PROFILES",
    "PROFILE_VALUES",
    "PlantConfig",
    "PlantSpreadConfig",
    "REALISTIC",
    "RECONFIGURATION_STRATEGIES",
    "Scenario",
    "SENSOR_FAULT_MODES",
    "ScenarioError",
    "SensorConfig",
    "TrajectoryConfig",
    "check_document",
    "check_fault_overlaps",
    "check_lcm_url",
    "default_scenario",
    "dump_scenario",
    "load_scenario",
    "override_paths",
    "profile_value",
    "resolve_fdi",
    "joint_fault_limit",
    "KnownJointFault",
    "shipped_scenario_text",
    "shipped_scenarios",
    "validate",
]
