"""Calibration load sets: the known wrenches a wrist calibration (drivers/calibration.py) is fitted to.

Two sources:

* ``default_load_set``: synthetic wrenches for the simulated wrist: +/- each
  axis alone at 30 % and 60 % of full scale (24 loads; the 60 % ones first
  when fewer are asked), then random combinations inside +/- 60 % of full
  scale on every axis at once (inside the wrist's range: its gains put the
  full-scale corner at ~70 % of the ADC half range).
* ``load_load_set``: a YAML file describing a real rig, each load either a
  dead weight or a direct wrench::

      gravity: 9.80665            # optional, m/s^2 (this default)
      loads:                      # the fit set, >= 12 loads
        - {mass: 2.0, gravity_dir: [0, 0, -1], lever_arm: [0.0, 0.0, 0.05]}
        - {mass: 1.0, gravity_dir: [1, 0, 0], lever_arm: [0.0, 0.10, 0.05], name: "Mz+"}
        - {wrench: [0, 0, 0, 0, 0, 1.5]}
      validation:                 # optional, same form
        - {mass: 0.5, gravity_dir: [0, -1, 0], lever_arm: [0.1, 0.0, 0.05]}

  ``gravity_dir`` is the direction of gravity in the sensor frame (normalized
  here), ``lever_arm`` the load's centre of mass from the sensor origin, m.
  SIGN: the wrench recorded is the SENSED wrench by the project convention
  (notes/common.md: the wrench the wrist applies to the hand, i.e. what holds
  the load up):  w = -(m g d, r x (m g d)).  A 2 kg weight hanging along -z
  reads Fz = +19.6 N.  A direct ``wrench`` is taken as that sensed wrench.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from hybrid_hil.drivers.calibration import DEFAULT_FULL_SCALE, CalibrationError, check_full_scale
from hybrid_hil.drivers.config import parse_yaml, read_text, short_repr

STANDARD_GRAVITY = 9.80665


class LoadSetError(CalibrationError):
    """A load-set file that cannot be used; the message names the file and the key."""


class LoadSet(NamedTuple):
    fit: np.ndarray          # K x 6, N and N*m
    validation: np.ndarray   # V x 6 (V may be 0)


def default_load_set(full_scale=DEFAULT_FULL_SCALE, n_fit: int = 24, n_validation: int = 12,
                     seed: int = 0, levels: tuple[float, ...] = (0.6, 0.3),
                     combo_fraction: float = 0.6) -> LoadSet:
    """Fit and validation wrenches that excite all six axes, within the wrist's range.

    Fit: +/- each axis alone at each of ``levels`` (fractions of full scale,
    in that order), then random combinations with every axis uniform in
    +/- combo_fraction of full scale.  Validation: random combinations only
    (independent of the fit set, from the same seed).
    """
    fs = check_full_scale(full_scale)
    if n_fit < 12:
        raise ValueError(f"n_fit: at least 12 loads are needed, got {n_fit}")
    if n_validation < 0:
        raise ValueError(f"n_validation: must be >= 0, got {n_validation}")
    if not levels or not all(0 < lv <= 1 for lv in levels):
        raise ValueError(f"levels: expected fractions of full scale in (0, 1], got {levels}")
    if not 0 < combo_fraction <= 1:
        raise ValueError(f"combo_fraction: must be in (0, 1], got {combo_fraction}")
    single = []
    for lv in levels:
        for j in range(6):
            for sgn in (1.0, -1.0):
                w = np.zeros(6)
                w[j] = sgn * lv * fs[j]
                single.append(w)
    rng = np.random.default_rng(seed)
    n_single = min(n_fit, len(single))
    combos = rng.uniform(-combo_fraction, combo_fraction, (n_fit - n_single, 6)) * fs
    fit = np.vstack([np.array(single[:n_single]), combos])
    val = rng.uniform(-combo_fraction, combo_fraction, (n_validation, 6)) * fs
    return LoadSet(fit, val.reshape(n_validation, 6))


def weight_wrench(mass: float, gravity_dir, lever_arm, gravity: float = STANDARD_GRAVITY) -> np.ndarray:
    """Sensed wrench of a dead weight: -(m g d, r x m g d), d = gravity direction (normalized)."""
    d = np.asarray(gravity_dir, dtype=float)
    f = mass * gravity * d / np.linalg.norm(d)
    return 0.0 - np.concatenate([f, np.cross(np.asarray(lever_arm, dtype=float), f)])


def _num(v, key: str, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise LoadSetError(f"{name}: {key}: expected a finite number, got {short_repr(v)}")
    return float(v)


def _vec(v, key: str, n: int, name: str) -> np.ndarray:
    if not isinstance(v, list) or len(v) != n:
        raise LoadSetError(f"{name}: {key}: expected a list of {n} numbers, got {short_repr(v)}")
    return np.array([_num(x, f"{key}[{i}]", name) for i, x in enumerate(v)])


def _load(d, key: str, gravity: float, name: str) -> np.ndarray:
    if not isinstance(d, dict):
        raise LoadSetError(f"{name}: {key}: expected a mapping (mass/gravity_dir/lever_arm or wrench), "
                               f"got {short_repr(d)}")
    for k in d:
        if k not in ("mass", "gravity_dir", "lever_arm", "wrench", "name"):
            raise LoadSetError(f"{name}: {key}.{k}: unknown key")
    if "name" in d and not isinstance(d["name"], str):
        raise LoadSetError(f"{name}: {key}.name: expected a string, got {short_repr(d['name'])}")
    if "wrench" in d:
        if any(k in d for k in ("mass", "gravity_dir", "lever_arm")):
            raise LoadSetError(f"{name}: {key}: give either wrench or mass/gravity_dir/lever_arm, not both")
        return _vec(d["wrench"], f"{key}.wrench", 6, name)
    for k in ("mass", "gravity_dir", "lever_arm"):
        if k not in d:
            raise LoadSetError(f"{name}: {key}.{k}: missing")
    mass = _num(d["mass"], f"{key}.mass", name)
    if mass <= 0:
        raise LoadSetError(f"{name}: {key}.mass: must be > 0 kg, got {mass}")
    gd = _vec(d["gravity_dir"], f"{key}.gravity_dir", 3, name)
    if np.linalg.norm(gd) == 0:
        raise LoadSetError(f"{name}: {key}.gravity_dir: must not be zero")
    arm = _vec(d["lever_arm"], f"{key}.lever_arm", 3, name)
    return weight_wrench(mass, gd, arm, gravity)


def load_set_from_dict(d, name: str = "load set") -> LoadSet:
    """Build a LoadSet from parsed YAML (see the module docstring for the format)."""
    if not isinstance(d, dict):
        raise LoadSetError(f"{name}: expected a mapping with 'loads', got {type(d).__name__}")
    for k in d:
        if k not in ("gravity", "loads", "validation"):
            raise LoadSetError(f"{name}: {k}: unknown key")
    if "loads" not in d:
        raise LoadSetError(f"{name}: loads: missing")
    g = _num(d.get("gravity", STANDARD_GRAVITY), "gravity", name)
    if g <= 0:
        raise LoadSetError(f"{name}: gravity: must be > 0, got {g}")
    out = []
    for key in ("loads", "validation"):
        lst = d.get(key, [])
        if lst is None:
            lst = []
        if not isinstance(lst, list) or (key == "loads" and not lst):
            raise LoadSetError(f"{name}: {key}: expected a non-empty list of loads, got {short_repr(lst)}")
        out.append(np.array([_load(x, f"{key}[{i}]", g, name) for i, x in enumerate(lst)]).reshape(-1, 6))
    return LoadSet(out[0], out[1])


def load_load_set(path) -> LoadSet:
    """Read a rig's load-set YAML file; CalibrationError "<file>: <key>: <what>" otherwise.

    The number of loads and their excitation are checked by the fit
    (calibration.check_load_set), not here.
    """
    return load_set_from_dict(parse_yaml(read_text(path, LoadSetError), str(path), LoadSetError), str(path))
