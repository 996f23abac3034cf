"""Network description files: round trip of the scenarios and every malformed-file message."""

from __future__ import annotations

import re

import pytest

from pnsmpc.errors import NetworkError, NetworkFileError
from pnsmpc.network.netfile import network_from_text, network_to_text, read_network, write_network
from pnsmpc.network.scenarios import SCENARIO_NAMES, load_scenario

GOOD = """
name = "two"
Tsim = 50
[[area]]
id = 1
H = 12.0
R = 0.05
D = 0.7
Tt = 0.65
Tg = 0.1
u_max = 0.5
[[area]]
id = 2
H = 10.0
R = 0.0625
D = 0.9
Tt = 0.4
Tg = 0.1
u_max = 0.65
[[tie]]
between = [1, 2]
P = 4.0
[[load_step]]
time = 5
area = 1
level = 0.15
"""


def write(tmp_path, text):
    path = tmp_path / "net.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_scenario_round_trip(tmp_path, name):
    net = load_scenario(name)
    path = tmp_path / f"{name}.toml"
    write_network(net, path)
    assert read_network(path) == net
    assert network_from_text(network_to_text(net)) == net


def test_scenario_contents():
    # paper Table 2 and section 1.3: scenario 3 drops area 4 but keeps area 5's id
    s3 = load_scenario(3)
    assert s3.area_ids == (1, 2, 3, 5)
    assert s3.areas[3].Tg == 0.15 and s3.areas[3].u_max == 0.5
    assert {frozenset(t.between) for t in s3.ties} == {frozenset(p) for p in ((1, 2), (2, 3), (2, 5))}
    assert load_scenario("scenario2").n_states == 20


def test_defaults_and_good_file(tmp_path):
    net = read_network(write(tmp_path, GOOD))
    assert net.Ts == 1.0 and net.Tsim == 50 and net.areas[0].theta_max == 0.1
    assert net.mpc.N == 15 and net.mpc.Q == (500.0, 0.01, 0.01, 10.0) and net.mpc.R == 10.0
    assert net.load_profile()[4:6, 0].tolist() == [0.0, 0.15]


def replace_once(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


H2 = "H = 10.0"
BAD = [
    ("missing name", lambda t: replace_once(t, 'name = "two"', ""), r"name: required field is missing"),
    ("misspelt field", lambda t: replace_once(t, "Tt = 0.65", "Ttt = 0.65"), r"area\[1\]\.Ttt: unknown key"),
    ("missing field", lambda t: replace_once(t, "Tg = 0.1\nu_max = 0.5", "u_max = 0.5"), r"area\[1\]\.Tg: required field is missing"),
    ("wrong type", lambda t: replace_once(t, H2, 'H = "ten"'), r"area\[2\]\.H: expected a number, found str 'ten'"),
    ("non-positive H", lambda t: replace_once(t, H2, "H = -1.0"), r"area\[2\]\.H: expected a finite number > 0, found -1\.0"),
    ("negative D", lambda t: replace_once(t, "D = 0.9", "D = -0.1"), r"area\[2\]\.D: expected a finite number >= 0, found -0\.1"),
    ("duplicate id", lambda t: replace_once(t, "id = 2", "id = 1"), r"area\[2\]\.id: expected a unique id, found 1 again"),
    ("tie to unknown", lambda t: replace_once(t, "between = [1, 2]", "between = [1, 9]"), r"tie\[1\]\.between: expected ids of existing areas, found unknown id 9"),
    ("tie to itself", lambda t: replace_once(t, "between = [1, 2]", "between = [2, 2]"), r"tie\[1\]\.between: expected two distinct areas"),
    ("second tie", lambda t: t + "[[tie]]\nbetween = [2, 1]\nP = 1.0\n", r"tie\[2\]\.between: expected at most one tie per pair"),
    ("tie not a pair", lambda t: replace_once(t, "between = [1, 2]", "between = [1]"), r"tie\[1\]\.between: expected two integer area ids, found list \[1\]"),
    ("step too late", lambda t: replace_once(t, "time = 5", "time = 50"), r"load_step\[1\]\.time: expected an integer sample in \[0, Tsim=50\), found 50"),
    ("step negative", lambda t: replace_once(t, "time = 5", "time = -1"), r"load_step\[1\]\.time: expected an integer sample in \[0, Tsim=50\), found -1"),
    ("step float time", lambda t: replace_once(t, "time = 5", "time = 5.5"), r"load_step\[1\]\.time: expected an integer, found float 5\.5"),
    ("step unknown area", lambda t: replace_once(t, "area = 1", "area = 4"), r"load_step\[1\]\.area: expected the id of an existing area, found unknown id 4"),
    ("two steps at one sample", lambda t: t + "[[load_step]]\ntime = 5\narea = 1\nlevel = -0.1\n",
     r"load_step\[2\]: expected one load step per sample and area, found a second step of area 1 at time 5 "
     r"\(load_step\[1\] is the first\)"),
    ("unknown top key", lambda t: "colour = 3\n" + t, r"colour: unknown key \(expected one of: name, Ts, Tsim"),
    ("bool as number", lambda t: replace_once(t, "P = 4.0", "P = true"), r"tie\[1\]\.P: expected a number, found bool True"),
    ("bad mpc Q", lambda t: t + "[mpc]\nQ = [1.0, 2.0]\n", r"mpc\.Q: expected an array of 4 numbers"),
    ("unknown mpc key", lambda t: t + "[mpc]\nhorizon = 3\n", r"mpc\.horizon: unknown key"),
    ("area not tables", lambda t: 'name = "x"\narea = 3\n', r"area: expected an array of tables \[\[area\]\], found int 3"),
    ("area entry not a table", lambda t: 'name = "x"\narea = [1, 2]\n', r"area\[1\]: expected a table, found int 1"),
    ("syntax error", lambda t: t + "this is not toml\n", r"expected valid TOML, found a syntax error"),
]


@pytest.mark.parametrize("case, edit, message", BAD, ids=[b[0] for b in BAD])
def test_malformed_file_names_file_and_field(tmp_path, case, edit, message):
    path = write(tmp_path, edit(GOOD))
    with pytest.raises(NetworkFileError, match=re.escape(str(path)) + r": " + message) as info:
        read_network(path)
    assert isinstance(info.value, NetworkError) and info.value.path == str(path)


def test_missing_file(tmp_path):
    with pytest.raises(NetworkFileError, match=r"nope\.toml: cannot read the file \(FileNotFoundError"):
        read_network(tmp_path / "nope.toml")


def test_unknown_scenario():
    with pytest.raises(NetworkError, match=r"scenario: expected one of scenario1, scenario2, scenario3 .*found 'scenario7'"):
        load_scenario("scenario7")


PLANT = """
[plant]
coupling = "nonlinear"
rate_limit = 0.0017
deadband = 0.0005
[[plant.area]]
id = 2
rate_limit = 0.1
"""


def test_plant_table_round_trip_and_per_area_values(tmp_path):
    net = read_network(write(tmp_path, GOOD + PLANT))
    assert net.plant.coupling == "nonlinear" and net.plant.describe() == (
        "coupling=nonlinear, rate_limit=0.0017, deadband=0.0005; area 2: rate_limit=0.1")
    assert net.plant.rate_limits(net).tolist() == [0.0017, 0.1] and net.plant.deadbands(net).tolist() == [0.0005] * 2
    assert network_from_text(network_to_text(net)) == net
    assert "[plant]" not in network_to_text(read_network(write(tmp_path, GOOD)))


BAD_PLANT = [
    ("negative rate limit", "[plant]\nrate_limit = -0.1\n", r"plant\.rate_limit: expected a finite number > 0, found -0\.1"),
    ("zero rate limit", "[plant]\nrate_limit = 0.0\n", r"plant\.rate_limit: expected a finite number > 0, found 0\.0"),
    ("infinite rate limit", "[plant]\nrate_limit = inf\n", r"plant\.rate_limit: expected a finite number > 0, found inf"),
    ("rate limit not a number", '[plant]\nrate_limit = "fast"\n', r"plant\.rate_limit: expected a number, found str 'fast'"),
    ("nan deadband", "[plant]\ndeadband = nan\n", r"plant\.deadband: expected a finite number >= 0, found nan"),
    ("negative deadband", "[plant]\ndeadband = -1e-3\n", r"plant\.deadband: expected a finite number >= 0, found -0\.001"),
    ("unknown coupling", '[plant]\ncoupling = "sine"\n', r"plant\.coupling: expected one of linear, nonlinear, found 'sine'"),
    ("coupling not a string", "[plant]\ncoupling = 1\n", r"plant\.coupling: expected a string \(linear or nonlinear\), found int 1"),
    ("unknown plant key", "[plant]\nratelimit = 0.1\n",
     r"plant\.ratelimit: unknown key \(expected one of: coupling, rate_limit, deadband, area\)"),
    ("plant not a table", None, r"plant: expected a table, found int 3"),
    ("overrides not tables", "[plant]\narea = 3\n", r"plant\.area: expected an array of tables \[\[plant\.area\]\], found int 3"),
    ("override of an unknown area", "[[plant.area]]\nid = 9\nrate_limit = 0.1\n",
     r"plant\.area\[1\]\.id: expected the id of an existing area, found unknown id 9"),
    ("second override of an area", "[[plant.area]]\nid = 2\n[[plant.area]]\nid = 2\n",
     r"plant\.area\[2\]\.id: expected at most one override per area, found area 2 again"),
    ("override without id", "[[plant.area]]\nrate_limit = 0.1\n", r"plant\.area\[1\]\.id: required field is missing"),
    ("unknown override key", "[[plant.area]]\nid = 1\ncoupling = \"nonlinear\"\n",
     r"plant\.area\[1\]\.coupling: unknown key \(expected one of: id, rate_limit, deadband\)"),
    ("negative override rate limit", "[[plant.area]]\nid = 2\nrate_limit = -1.0\n",
     r"plant\.area\[1\]\.rate_limit: expected a finite number > 0, found -1\.0"),
    ("negative override deadband", "[[plant.area]]\nid = 2\ndeadband = -1.0\n",
     r"plant\.area\[1\]\.deadband: expected a finite number >= 0, found -1\.0"),
]


@pytest.mark.parametrize("case, table, message", BAD_PLANT, ids=[b[0] for b in BAD_PLANT])
def test_malformed_plant_table_names_file_and_field(tmp_path, case, table, message):
    path = write(tmp_path, "plant = 3\n" + GOOD if table is None else GOOD + table)
    with pytest.raises(NetworkFileError, match=re.escape(str(path)) + r": " + message):
        read_network(path)
