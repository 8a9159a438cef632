# ruff: noqa: E501
# (models as M: maths-style alias; builders take explicit arguments; HTML/.tir template lines)
"""A fitted Magic Formula as a TNO/MSC ``.tir`` property file (PAC2002, longitudinal pure slip).

Only what a flat-track-free roller test identifies is set: ``FNOMIN`` = the test's normal load
N = W / cos(beta/2) (so dfz = 0 at the test load), ``PCX1``, ``PDX1``, ``PEX1``, ``PKX1``; the load
dependence (``PDX2``, ``PEX2``, ``PEX3``, ``PKX2``, ``PKX3``), shifts (``PHX*``, ``PVX*``) and the
asymmetry ``PEX4`` are written as 0 and every ``L*`` scaling factor as 1. Lateral, aligning and
combined-slip sections are absent: MF tools that need them must take them from another source.
Units SI (``[UNITS]``: meter, newton, second, radian, kilogram).
"""

from __future__ import annotations

import re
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


def _fmt(v: float) -> str:
    return f"{v:.10g}"


def tir_text(p: MagicFormulaParams, *, title: str, source: str, unloaded_radius_m: float | None = None) -> str:
    """The property file text."""
    lines = [
        "[MDI_HEADER]", "FILE_TYPE                = 'tir'", "FILE_VERSION             = 3.0",
        "FILE_FORMAT              = 'ASCII'",
        f"! {title}", f"! source: {source}",
        "! fitted on a roller brake tester (rbt fit): longitudinal pure slip only, mu = Fx/N, N = W/cos(beta/2)",
        "$" + "-" * 60 + "units", "[UNITS]", "LENGTH                   = 'meter'", "FORCE                    = 'newton'",
        "ANGLE                    = 'radians'", "MASS                     = 'kg'", "TIME                     = 'second'",
        "$" + "-" * 60 + "model", "[MODEL]", "PROPERTY_FILE_FORMAT     = 'PAC2002'", "TYRESIDE                 = 'LEFT'",
        "LONGVL                   = 1.5             $Measurement speed [m/s] (roller tester: ~1.5 m/s)",
    ]
    if unloaded_radius_m is not None:
        lines += ["$" + "-" * 60 + "dimension", "[DIMENSION]",
                  f"UNLOADED_RADIUS          = {_fmt(unloaded_radius_m)}   $Free tyre radius"]
    lines += ["$" + "-" * 60 + "vertical", "[VERTICAL]",
              f"FNOMIN                   = {_fmt(p.FNOMIN)}   $Nominal wheel load (the test's normal force)",
              "$" + "-" * 60 + "scaling", "[SCALING_COEFFICIENTS]"]
    lines += [f"{k:<24} = {_fmt(getattr(p, k))}" for k in SCALING_KEYS]
    lines += ["$" + "-" * 60 + "longitudinal", "[LONGITUDINAL_COEFFICIENTS]"]
    lines += [f"{k:<24} = {_fmt(getattr(p, k)):<16} ${_COMMENTS[k]}" for k in LONGITUDINAL_KEYS]
    return "\n".join(lines) + "\n"


def write_tir(path: str | Path, p: MagicFormulaParams, *, title: str, source: str,
              unloaded_radius_m: float | None = None) -> Path:
    out = Path(path)
    out.write_text(tir_text(p, title=title, source=source, unloaded_radius_m=unloaded_radius_m), encoding="utf-8")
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
    return MagicFormulaParams(**vals)
