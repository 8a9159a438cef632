"""rbt_common.fields: parameter files that are not YAML text fail in one line naming the file."""

from __future__ import annotations

import random
from pathlib import Path

import pytest
import yaml
from rbt_common.errors import ConfigError
from rbt_common.fields import read_yaml_tree, yaml_error_text


def test_a_yaml_syntax_error_is_one_line_with_its_place(tmp_path: Path) -> None:
    p = tmp_path / "cell.yaml"
    p.write_text("/**:\n  ros__parameters:\n    cell: {roller_radius_m: [\n", encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        read_yaml_tree(p)
    text = str(exc.value)
    # PyYAML's own text is four lines with a snippet; the place is the end of the file (line 4)
    assert text.startswith(f"parameter file {p} is not valid YAML: line 4, column 1: ")
    assert "\n" not in text


def test_random_bytes_are_not_a_parameter_file(tmp_path: Path) -> None:
    p = tmp_path / "junk.yaml"
    p.write_bytes(random.Random(4).randbytes(1000))
    with pytest.raises(ConfigError, match=r"parameter file .*junk.yaml is not UTF-8 text"):
        read_yaml_tree(p)  # was UnicodeDecodeError
    with pytest.raises(ConfigError, match="cannot read parameter file"):
        read_yaml_tree(tmp_path / "missing.yaml")
    p.write_text("- a list\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="does not hold a mapping"):
        read_yaml_tree(p)


def test_yaml_error_text_without_a_mark() -> None:
    assert yaml_error_text(yaml.YAMLError("two\n  lines")) == "two lines"
