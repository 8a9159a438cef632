"""Where the fitter's inputs come from: the cell configuration, the true tire, the tire's identity.

The fitter reads only the **cell configuration** (``rbt_common.cell``: geometry, sensors, wheel
load; docs/interfaces.md) plus its own ``estimator:`` tuning section. It never reads a plant model
for the tester, and it never falls back to the paper's tester:

* ``--cell FILE`` (a ROS parameter file with a ``cell:`` section), else
* the bag's recorded cell configuration (custom metadata, :data:`BAG_CELL_KEYS`: ``rbt.cell_yaml``
  written by the simulator and the cell, or the recorder's ``tester_configuration`` text when it
  holds a ``cell:`` section), else
* :class:`~rbt_estimator.fit.errors.CellConfigError` naming what was looked for.

The **true tire curve** exists only for simulated bags: the tire section of the plant model the
bag records (:data:`BAG_PLANT_KEYS`: ``rbt.plant_yaml`` section ``plant.tire``; the recorder's
``tester_configuration`` when it holds a plant model; the legacy ``rbt.params_yaml`` section
``tire``), built with :func:`rbt_common.tire.tire_params_from_dict`. Absent: no truth comparison
of fitted curves, and the report says so.

The **vehicle and tire of a test** decide which tests may be combined into one fit: the
``vehicle_id`` and ``tire_id`` of the test's start_test request (recorded in the TESTING
transition's ``cell/state``), else the bag's metadata ``rbt.vehicle_id`` / ``rbt.tire_id`` (an
operator's ``recorder --metadata``); a simulated bag's recorded plant tire is part of the tire's
identity too (two labels on different simulated tires are different tires). Tests are combined
only when their vehicle and their **known** tire identity are equal (pipeline.group_basis): a
test whose tire is unknown (no id, no recorded plant tire) is never combined with anything.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rbt_common.cell import CellConfig, cell_from_tree, load_cell
from rbt_common.errors import ConfigError
from rbt_common.fields import YAML_LOADER, get_dotted, read_yaml_tree, unwrap
from rbt_common.tire import TireModelParams, tire_params_from_dict

from rbt_estimator.core.config import EstimatorConfig, config_from_cell, tuning_from_tree
from rbt_estimator.fit.errors import CellConfigError

#: custom-metadata keys that may hold the cell configuration, in order of preference
BAG_CELL_KEYS: tuple[tuple[str, str], ...] = (
    ("rbt.cell_yaml", "the cell configuration recorded with the bag"),
    ("tester_configuration", "the recorder's --tester-config text"),
)
#: custom-metadata keys that may hold a plant model with a tire section: (key, dotted section, what)
BAG_PLANT_KEYS: tuple[tuple[str, str, str], ...] = (
    ("rbt.plant_yaml", "plant.tire", "the simulator's plant model"),
    ("tester_configuration", "plant.tire", "the recorder's --tester-config text"),
    ("rbt.params_yaml", "tire", "the simulator's legacy resolved parameters"),
)
#: custom-metadata key of an operator-given tire identifier (e.g. a DOT code or a fleet tire number)
TIRE_ID_KEY = "rbt.tire_id"
#: custom-metadata key of an operator-given vehicle identifier (e.g. a VIN or a registration)
VEHICLE_ID_KEY = "rbt.vehicle_id"


@dataclass(frozen=True)
class CellSource:
    """A cell configuration and where it came from."""

    cell: CellConfig
    source: str
    #: the ``estimator:`` tuning section of the same parameter tree (empty when there is none)
    estimator_section: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TrueTire:
    """The tire a simulated bag was made with (``params`` None: not recorded, ``why`` says so)."""

    params: TireModelParams | None
    source: str


def _estimator_section(tree: Mapping[str, Any]) -> Mapping[str, Any]:
    est = get_dotted(unwrap(tree), "estimator")
    return est if isinstance(est, Mapping) else {}


def cell_source_from_file(path: str | Path) -> CellSource:
    """``--cell FILE``: the ``cell:`` section (every key required) and the ``estimator:`` section."""
    try:
        cell = load_cell(path)
        tree = read_yaml_tree(path)
    except ConfigError as exc:
        raise CellConfigError(str(exc)) from exc
    return CellSource(cell, f"--cell {path}", _estimator_section(tree))


def _yaml_tree(text: str) -> Mapping[str, Any]:
    doc = yaml.load(text, Loader=YAML_LOADER)
    if not isinstance(doc, Mapping):
        raise ConfigError("not a YAML mapping")
    return doc


def cell_from_metadata(custom: Mapping[str, str]) -> tuple[CellSource | None, list[str]]:
    """The bag's recorded cell configuration (None when there is none) and the problems seen."""
    problems: list[str] = []
    for key, what in BAG_CELL_KEYS:
        text = custom.get(key)
        if not text:
            continue
        try:
            tree = _yaml_tree(text)
            if get_dotted(unwrap(tree), "cell") is None:
                problems.append(f"metadata {key} holds no cell section")
                continue
            cell = cell_from_tree(tree)
        except (ConfigError, yaml.YAMLError) as exc:
            problems.append(f"metadata {key} unreadable ({type(exc).__name__}: {exc})")
            continue
        return CellSource(cell, f"bag metadata {key} ({what})", _estimator_section(tree)), problems
    if "rbt.params_yaml" in custom:
        problems.append("metadata rbt.params_yaml is the simulator's legacy parameter set, not a cell configuration")
    return None, problems


def resolve_cell(custom: Mapping[str, str], given: CellSource | None, bag: str) -> tuple[CellSource, list[str]]:
    """The cell configuration of one bag: ``given`` (``--cell``) wins over the bag's recorded one;
    notes say when both exist and differ. CellConfigError when there is neither."""
    recorded, problems = cell_from_metadata(custom)
    notes: list[str] = []
    if given is not None:
        if recorded is not None and recorded.cell != given.cell:
            diff = [k for k, v in given.cell.as_dict().items() if recorded.cell.as_dict()[k] != v]
            notes.append(f"{given.source} differs from the bag's {recorded.source} in {', '.join(diff)}; "
                         f"{given.source} is used")
        return given, notes
    if recorded is None:
        why = "; ".join(problems) if problems else "no metadata key " + " or ".join(k for k, _ in BAG_CELL_KEYS)
        what = "records no usable cell configuration" if problems else "records no cell configuration"
        raise CellConfigError(f"{bag}: the bag {what} ({why}); pass --cell FILE "
                              "(a parameter file with a cell: section, e.g. the cell's own configuration); "
                              "nothing falls back to the paper's tester")
    return recorded, notes + problems


def estimator_config(src: CellSource) -> EstimatorConfig:
    """The estimator configuration of a cell: geometry, wheel load and load-cell range from the cell
    configuration, tuning from the ``estimator:`` section of the same file (nothing from a plant;
    the drive and the load-cell noise come from the calibration record, core/calibration.py)."""
    try:
        tuning = tuning_from_tree({"estimator": dict(src.estimator_section)} if src.estimator_section else {})
        return config_from_cell(src.cell, tuning)
    except ValueError as exc:
        raise CellConfigError(f"{src.source}: {exc}") from exc


def _tire_from_section(section: object, prefix: str) -> TireModelParams:
    if not isinstance(section, Mapping):
        raise ConfigError(f"{prefix} = {section!r}: must be a mapping with model and a <model> section")
    model = section.get("model")
    if not isinstance(model, str):
        raise ConfigError(f"{prefix}.model = {model!r}: must name the tire model")
    values = section.get(model, {})
    if not isinstance(values, Mapping):
        raise ConfigError(f"{prefix}.{model} = {values!r}: must be a mapping of the model's parameters")
    return tire_params_from_dict(model, dict(values), prefix=prefix)


def true_tire_from_metadata(custom: Mapping[str, str]) -> TrueTire:
    """The tire of the plant model the bag records (see the module doc); never assumed."""
    problems: list[str] = []
    for key, dotted, what in BAG_PLANT_KEYS:
        text = custom.get(key)
        if not text:
            continue
        try:
            section = get_dotted(unwrap(_yaml_tree(text)), dotted)
            if section is None:
                problems.append(f"metadata {key} has no {dotted} section")
                continue
            tire = _tire_from_section(section, dotted)
        except (ConfigError, yaml.YAMLError) as exc:
            problems.append(f"metadata {key} {dotted} unreadable ({type(exc).__name__}: {exc})")
            continue
        return TrueTire(tire, f"bag metadata {key} {dotted} ({what}; {type(tire).__name__})")
    why = "; ".join(problems) if problems else "the bag records no plant model"
    return TrueTire(None, f"no true tire curve: {why}")


def tire_identity(custom: Mapping[str, str], true_tire: TrueTire, tire_id: str = "") -> str | None:
    """The known identity of the tested tire (None: unknown, never combined with anything).

    The test's ``tire_id`` (its start_test request), else the bag's ``rbt.tire_id``; and the
    recorded plant tire of a simulated bag (its parameters) beside it."""
    tid = tire_id.strip() or custom.get(TIRE_ID_KEY, "").strip()
    parts = [f"tire_id {tid}"] if tid else []
    if true_tire.params is not None:
        from dataclasses import asdict

        body = json.dumps(asdict(true_tire.params), sort_keys=True)
        parts.append(f"recorded plant tire {type(true_tire.params).__name__} {body}")
    return "; ".join(parts) if parts else None


def vehicle_and_tire(custom: Mapping[str, str], true_tire: TrueTire, vehicle_id: str = "",
                  tire_id: str = "") -> dict[str, str | None]:
    """The report keys of a test's vehicle and tire: ``vehicle_id`` and ``tire_id`` (the test's
    request, else the bag's metadata; None = unknown) and ``tire_identity`` (:func:`tire_identity`)."""
    vid = vehicle_id.strip() or custom.get(VEHICLE_ID_KEY, "").strip()
    tid = tire_id.strip() or custom.get(TIRE_ID_KEY, "").strip()
    return {"vehicle_id": vid or None, "tire_id": tid or None,
            "tire_identity": tire_identity(custom, true_tire, tid)}

