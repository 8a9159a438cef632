# ruff: noqa: E501
# (.tir template lines)
"""A fitted Magic Formula as a TNO/MSC ``.tir`` property file (PAC2002, longitudinal pure slip).

What the file holds, section by section (units SI: ``[UNITS]`` meter, newton, second, radian, kg):

* ``[MODEL]``: ``PROPERTY_FILE_FORMAT = 'PAC2002'``, ``FITTYP = 6`` (MF 5.2 / PAC2002 equations),
  ``USE_MODE = 1`` (longitudinal force and vertical force only: what a roller test identifies;
  a PAC2002 tool with use mode 0 computes no Fx at all), ``LONGVL`` = the test's roller surface
  speed, ``VXLOW``.
* ``[DIMENSION]``: ``UNLOADED_RADIUS`` (the tested tire's free radius).
* ``[VERTICAL]``: ``FNOMIN`` = the normal load at which the coefficients were identified. On a
  roller tester that is the tire normal load ``N = W / cos(beta/2)`` (the sum of both roller
  normal forces), not the wheel load ``W``; the file's comment gives both. ``VERTICAL_STIFFNESS``
  and ``VERTICAL_DAMPING`` (a PAC2002 loader derives its vertical force from them).
* ``[LONG_SLIP_RANGE]`` ``KPUMIN``/``KPUMAX``: the slip range of the data (kappa < 0 braking;
  the driving side is the fit's odd mirror image, not measured). ``[SLIP_ANGLE_RANGE]`` and
  ``[INCLINATION_ANGLE_RANGE]`` are 0..0 (no lateral data, camber 0). ``[VERTICAL_FORCE_RANGE]``
  ``FZMIN``/``FZMAX``: the loads tested.
* ``[SCALING_COEFFICIENTS]``: every ``L*`` factor 1.
* ``[LONGITUDINAL_COEFFICIENTS]``: ``PCX1``, ``PDX1``, ``PEX1``, ``PKX1`` fitted; the load
  dependence (``PDX2``, ``PEX2``, ``PEX3``, ``PKX2``, ``PKX3``), shifts (``PHX*``, ``PVX*``) and
  the asymmetry ``PEX4`` are 0: one load identifies no load dependence (mu is taken as independent
  of the load), and a pure braking test no shift.

Lateral, aligning, overturning, rolling-resistance and combined-slip sections are absent (not
measured): a tool that needs them must take them from another source. A value the roller test
does not measure (the radius and vertical stiffness unless given) is marked ``$ASSUMED`` in the
file and listed in :attr:`TirExtras.assumed`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from rbt_common.errors import TirFormatError
from rbt_common.tire import MagicFormulaParams

LONGITUDINAL_KEYS = ("PCX1", "PDX1", "PDX2", "PDX3", "PEX1", "PEX2", "PEX3", "PEX4", "PKX1", "PKX2", "PKX3",
                     "PHX1", "PHX2", "PVX1", "PVX2")
SCALING_KEYS = ("LFZO", "LCX", "LMUX", "LEX", "LKX", "LHX", "LVX")
_COMMENTS = {
    "PCX1": "Shape factor Cfx for longitudinal force", "PDX1": "Longitudinal friction Mux at Fznom",
    "PDX2": "Variation of friction Mux with load", "PDX3": "Variation of friction Mux with camber squared",
    "PEX1": "Longitudinal curvature Efx at Fznom", "PEX2": "Variation of curvature Efx with load",
    "PEX3": "Variation of curvature Efx with load squared", "PEX4": "Factor in curvature Efx while driving",
    "PKX1": "Longitudinal slip stiffness Kfx/Fz at Fznom", "PKX2": "Variation of slip stiffness Kfx/Fz with load",
    "PKX3": "Exponent in slip stiffness Kfx/Fz with load", "PHX1": "Horizontal shift Shx at Fznom",
    "PHX2": "Variation of shift Shx with load", "PVX1": "Vertical shift Svx/Fz at Fznom",
    "PVX2": "Variation of shift Svx/Fz with load",
}
#: USE_MODE 1: Fx and Fz only (TNO/MSC convention: 0 Fz only, 1 Fx, 2 Fy/Mz, 3 uncombined, 4 combined)
USE_MODE_LONGITUDINAL = 1
#: FITTYP 6: Magic Formula 5.2 / PAC2002 equations
FITTYP_PAC2002 = 6
#: nominal values written (marked $ASSUMED) when the tire's radius / vertical stiffness are not given:
#: a passenger-car tire (205/55 R16: free radius 0.316 m, ~200 kN/m, ~500 N s/m)
ASSUMED_UNLOADED_RADIUS_M = 0.316
ASSUMED_VERTICAL_STIFFNESS_N_M = 200000.0
ASSUMED_VERTICAL_DAMPING_N_S_M = 500.0


@dataclass(frozen=True)
class TirExtras:
    """Everything of a complete property file besides the longitudinal coefficients.

    ``None`` for the radius, stiffness or damping writes the ASSUMED_* value, marked in the file and
    listed in :attr:`assumed`. Ranges: ``slip_max`` is the largest slip of the data (KPUMIN =
    -slip_max, KPUMAX = +slip_max: driving mirrored); ``fz_min_n``/``fz_max_n`` the loads tested.
    """

    unloaded_radius_m: float | None = None
    vertical_stiffness_n_m: float | None = None
    vertical_damping_n_s_m: float | None = None
    slip_max: float = 1.0
    fz_min_n: float | None = None  # None: FNOMIN
    fz_max_n: float | None = None
    wheel_load_n: float | None = None  # W, for the FNOMIN comment
    speed_m_s: float = 1.5  # LONGVL: the test's roller surface speed

    def __post_init__(self) -> None:
        for name in ("unloaded_radius_m", "vertical_stiffness_n_m", "vertical_damping_n_s_m", "fz_min_n",
                     "fz_max_n", "wheel_load_n"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, int | float) and math.isfinite(v) and v > 0.0):
                raise TirFormatError(f"{name} = {v!r}: must be a finite number > 0 (or None)")
        if not (math.isfinite(self.slip_max) and 0.0 < self.slip_max <= 1.0):
            raise TirFormatError(f"slip_max = {self.slip_max!r}: must be in (0, 1]")
        if not (math.isfinite(self.speed_m_s) and self.speed_m_s > 0.0):
            raise TirFormatError(f"speed_m_s = {self.speed_m_s!r}: must be > 0 m/s")

    @property
    def assumed(self) -> tuple[str, ...]:
        """The keys written with an assumed (not measured, not given) value."""
        out = []
        if self.unloaded_radius_m is None:
            out.append("UNLOADED_RADIUS")
        if self.vertical_stiffness_n_m is None:
            out.append("VERTICAL_STIFFNESS")
        if self.vertical_damping_n_s_m is None:
            out.append("VERTICAL_DAMPING")
        return tuple(out)


@dataclass(frozen=True)
class TirFile:
    """A property file read back: the longitudinal Magic Formula and the other values this module writes."""

    params: MagicFormulaParams
    use_mode: int | None
    fittyp: int | None
    unloaded_radius_m: float | None
    vertical_stiffness_n_m: float | None
    vertical_damping_n_s_m: float | None
    kpumin: float | None
    kpumax: float | None
    fzmin_n: float | None
    fzmax_n: float | None
    longvl_m_s: float | None


def _fmt(v: float) -> str:
    return f"{v:.10g}"


def _kv(key: str, value: str, comment: str = "") -> str:
    return f"{key:<24} = {value:<18}" + (f" ${comment}" if comment else "")


def tir_text(p: MagicFormulaParams, *, title: str, source: str, unloaded_radius_m: float | None = None,
             extras: TirExtras | None = None) -> str:
    """The property file text (see the module doc). ``unloaded_radius_m`` is a shortcut for
    ``extras.unloaded_radius_m``."""
    x = extras or TirExtras(unloaded_radius_m=unloaded_radius_m)
    if unloaded_radius_m is not None and x.unloaded_radius_m is None:
        x = TirExtras(unloaded_radius_m, x.vertical_stiffness_n_m, x.vertical_damping_n_s_m, x.slip_max,
                      x.fz_min_n, x.fz_max_n, x.wheel_load_n, x.speed_m_s)

    def val(v: float | None, assumed: float, comment: str) -> tuple[str, str]:
        if v is None:
            return _fmt(assumed), f"ASSUMED (not measured on the roller tester): {comment}"
        return _fmt(v), comment

    r, rc = val(x.unloaded_radius_m, ASSUMED_UNLOADED_RADIUS_M, "Free tyre radius [m]")
    k, kc = val(x.vertical_stiffness_n_m, ASSUMED_VERTICAL_STIFFNESS_N_M, "Tyre vertical stiffness [N/m]")
    c, cc = val(x.vertical_damping_n_s_m, ASSUMED_VERTICAL_DAMPING_N_S_M, "Tyre vertical damping [N s/m]")
    w_txt = f"; wheel load W = {_fmt(x.wheel_load_n)} N" if x.wheel_load_n is not None else ""
    fzmin = x.fz_min_n if x.fz_min_n is not None else p.FNOMIN
    fzmax = x.fz_max_n if x.fz_max_n is not None else p.FNOMIN
    sep = "$" + "-" * 60
    lines = [
        "[MDI_HEADER]", "FILE_TYPE                = 'tir'", "FILE_VERSION             = 3.0",
        "FILE_FORMAT              = 'ASCII'",
        f"! {title}", f"! source: {source}",
        "! fitted on a roller brake tester (rbt fit): longitudinal pure slip only, mu = Fx/N, N = W/cos(beta/2)",
        "! only [LONGITUDINAL_COEFFICIENTS] PCX1 PDX1 PEX1 PKX1 are identified; lateral, aligning, overturning,",
        "! rolling-resistance and combined-slip data are absent; values marked ASSUMED were not measured",
        sep + "units", "[UNITS]", "LENGTH                   = 'meter'", "FORCE                    = 'newton'",
        "ANGLE                    = 'radians'", "MASS                     = 'kg'", "TIME                     = 'second'",
        sep + "model", "[MODEL]", "PROPERTY_FILE_FORMAT     = 'PAC2002'",
        _kv("FITTYP", str(FITTYP_PAC2002), "Magic Formula 5.2 / PAC2002 equations"),
        _kv("USE_MODE", str(USE_MODE_LONGITUDINAL), "Fx and Fz only (pure longitudinal slip)"),
        "TYRESIDE                 = 'LEFT'",
        _kv("LONGVL", _fmt(x.speed_m_s), "Measurement speed [m/s] (roller surface speed)"),
        _kv("VXLOW", "1", "Lower boundary of the speed in the slip calculation [m/s]"),
        sep + "dimension", "[DIMENSION]", _kv("UNLOADED_RADIUS", r, rc),
        sep + "vertical", "[VERTICAL]",
        _kv("FNOMIN", _fmt(p.FNOMIN), f"Nominal tire normal load Fz0 [N] = the test's N = W/cos(beta/2){w_txt}"),
        _kv("VERTICAL_STIFFNESS", k, kc), _kv("VERTICAL_DAMPING", c, cc),
        sep + "long_slip_range", "[LONG_SLIP_RANGE]",
        _kv("KPUMIN", _fmt(-x.slip_max), "Minimum valid longitudinal slip (braking, measured)"),
        _kv("KPUMAX", _fmt(x.slip_max), "Maximum valid longitudinal slip (driving: mirrored, not measured)"),
        sep + "slip_angle_range", "[SLIP_ANGLE_RANGE]",
        _kv("ALPMIN", "0", "No lateral data"), _kv("ALPMAX", "0", "No lateral data"),
        sep + "inclination_angle_range", "[INCLINATION_ANGLE_RANGE]",
        _kv("CAMMIN", "0", "Camber 0 on the rollers"), _kv("CAMMAX", "0", "Camber 0 on the rollers"),
        sep + "vertical_force_range", "[VERTICAL_FORCE_RANGE]",
        _kv("FZMIN", _fmt(fzmin), "Lowest normal load tested [N]"),
        _kv("FZMAX", _fmt(fzmax), "Highest normal load tested [N]"),
        sep + "scaling", "[SCALING_COEFFICIENTS]"]
    lines += [_kv(k_, _fmt(getattr(p, k_))) for k_ in SCALING_KEYS]
    lines += [sep + "longitudinal", "[LONGITUDINAL_COEFFICIENTS]"]
    lines += [_kv(k_, _fmt(getattr(p, k_)), _COMMENTS[k_]) for k_ in LONGITUDINAL_KEYS]
    return "\n".join(lines) + "\n"


def write_tir(path: str | Path, p: MagicFormulaParams, *, title: str, source: str,
              unloaded_radius_m: float | None = None, extras: TirExtras | None = None) -> Path:
    out = Path(path)
    out.write_text(tir_text(p, title=title, source=source, unloaded_radius_m=unloaded_radius_m, extras=extras),
                   encoding="utf-8")
    return out


_LINE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*([^$!]*)")


def parse_tir(text: str) -> dict[str, dict[str, str | float]]:
    """Sections -> key -> value (numbers as float, quoted strings unquoted); comments ($, !) dropped."""
    out: dict[str, dict[str, str | float]] = {}
    section = ""
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line[0] in "$!":
            continue
        if line.startswith("["):
            if not line.endswith("]"):
                raise TirFormatError(f"bad section header {raw!r}")
            section = line[1:-1].strip().upper()
            out.setdefault(section, {})
            continue
        m = _LINE.match(line)
        if not m:
            raise TirFormatError(f"cannot parse line {raw!r}")
        key, val = m.group(1).upper(), m.group(2).strip()
        if val.startswith("'") and val.endswith("'"):
            out.setdefault(section, {})[key] = val[1:-1]
        else:
            try:
                out.setdefault(section, {})[key] = float(val)
            except ValueError as exc:
                raise TirFormatError(f"{key}: not a number: {val!r}") from exc
    return out


def read_tir(path: str | Path) -> MagicFormulaParams:
    """The longitudinal Magic Formula of a .tir file (PAC2002 names; absent keys take their defaults)."""
    return read_tir_file(path).params


def read_tir_file(path: str | Path) -> TirFile:
    """Every value this module writes (None where the file lacks it); FNOMIN is required."""
    doc = parse_tir(Path(path).read_text(encoding="utf-8"))
    vals: dict[str, float] = {}
    fnomin = doc.get("VERTICAL", {}).get("FNOMIN")
    if not isinstance(fnomin, float):
        raise TirFormatError(f"{path}: [VERTICAL] FNOMIN missing")
    vals["FNOMIN"] = fnomin
    for sec, keys in (("LONGITUDINAL_COEFFICIENTS", LONGITUDINAL_KEYS), ("SCALING_COEFFICIENTS", SCALING_KEYS)):
        for k in keys:
            v = doc.get(sec, {}).get(k)
            if isinstance(v, float):
                vals[k] = v

    def num(sec: str, key: str) -> float | None:
        v = doc.get(sec, {}).get(key)
        return v if isinstance(v, float) else None

    use_mode, fittyp = num("MODEL", "USE_MODE"), num("MODEL", "FITTYP")
    return TirFile(MagicFormulaParams(**vals), int(use_mode) if use_mode is not None else None,
                   int(fittyp) if fittyp is not None else None, num("DIMENSION", "UNLOADED_RADIUS"),
                   num("VERTICAL", "VERTICAL_STIFFNESS"), num("VERTICAL", "VERTICAL_DAMPING"),
                   num("LONG_SLIP_RANGE", "KPUMIN"), num("LONG_SLIP_RANGE", "KPUMAX"),
                   num("VERTICAL_FORCE_RANGE", "FZMIN"), num("VERTICAL_FORCE_RANGE", "FZMAX"),
                   num("MODEL", "LONGVL"))
