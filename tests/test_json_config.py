"""The one JSON-config reader: every bad file is one InputError naming it; unknown keys are refused by name."""

from __future__ import annotations

import json

import pytest

from tirl_phys.errors import InputError, ScenarioError
from tirl_phys.json_config import check_keys, read_json
from tirl_phys.physics.fleet import FleetSpec
from tirl_phys.physics.margins import Thresholds
from tirl_phys.plan import Plan
from tirl_phys.scenario import Scenario


def test_read_json_names_the_file_for_every_problem(tmp_path):
    good = tmp_path / "a.json"
    good.write_text('{"x": 1}')
    assert read_json(good, obj=True) == {"x": 1}
    with pytest.raises(InputError, match=r"nope\.json: fleet file not found"):
        read_json(tmp_path / "nope.json", "fleet file")
    with pytest.raises(InputError, match=r"nope\.json: no such file \(hint\)"):
        read_json(tmp_path / "nope.json", missing="no such file (hint)")
    with pytest.raises(InputError, match="is a folder"):
        read_json(tmp_path)
    bad = tmp_path / "bad.json"
    bad.write_text('{"x": 1,,}')
    with pytest.raises(InputError, match=r"bad\.json: invalid JSON \(.* at line 1 column 9\)"):
        read_json(bad)
    binary = tmp_path / "bin.json"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(InputError, match="not a text file"):
        read_json(binary)
    arr = tmp_path / "arr.json"
    arr.write_text("[1, 2]")
    with pytest.raises(InputError, match="expected a JSON object, got list"):
        read_json(arr, obj=True)
    with pytest.raises(ScenarioError):
        read_json(tmp_path / "nope.json", error=ScenarioError)


def test_check_keys_names_key_file_and_the_closest_known_key():
    check_keys({"a": 1}, {"a", "b"}, "f.json")
    with pytest.raises(
        InputError, match=r"^f\.json: field cel_size is unknown \(known: cell_size, name\); did you mean"
    ):
        check_keys({"cel_size": 1}, {"cell_size", "name"}, "f.json", "field")


def test_a_misspelt_optional_scenario_key_is_refused(tmp_path, capsys):
    from conftest import run_cli

    path = tmp_path / "typo.json"
    path.write_text(json.dumps({"grid": ["...."], "starts": [[0, 0]], "goals": [[0, 3]], "cel_size": 1.0}))
    with pytest.raises(ScenarioError, match=r"typo\.json: scenario key cel_size is unknown .*did you mean cell_size"):
        Scenario.load(path)
    code, out, err = run_cli(capsys, "check", path)
    assert code == 2 and "cel_size" in err and str(path) in err and len(err.strip().splitlines()) == 1


def test_every_config_class_reads_through_it(tmp_path):
    f = tmp_path / "fleet.json"
    f.write_text(json.dumps({"latncy": [0, 0.01]}))
    with pytest.raises(InputError, match=r"fleet\.json: fleet field latncy is unknown"):
        FleetSpec.load(f)
    t = tmp_path / "t.json"
    t.write_text("{")
    with pytest.raises(InputError, match=r"t\.json: invalid JSON"):
        Thresholds.load(t)
    with pytest.raises(InputError, match=r"p\.json: no such file"):
        Plan.load(tmp_path / "p.json")
    with pytest.raises(InputError, match=r"fleet file not found"):
        FleetSpec.load(tmp_path / "none.json")
