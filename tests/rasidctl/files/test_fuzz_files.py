"""Issue 13: a file-and-flag fuzz of everything rasidctl reads from a user.

Configuration files (random YAML text, random documents, and mutations of
``defaults.yaml``: deep nesting, aliases, huge numbers, NUL, odd keys, wrong
types), trajectories (``--trajectory`` strings, CSV reference files,
``--cycles``) and recordings (CSV files for ``rasidctl plot``).  Every example
runs ``rasidctl.cli.main(argv)`` in a worker process limited to 3 GiB of
address space with a hang timeout (``hostile_worker.py``); it must end with
exit 0, 2 or 3 — 2 or 3 with exactly one stderr line — without a traceback,
a Python warning or an unbounded stderr line, and within the memory limit.

Configuration and trajectory examples run ``check-config FILE --trajectory X``
(it loads, designs and plans exactly as ``run`` does); ``--cycles`` runs a
level-1 ``simulate``; recordings run ``plot``.  Hypothesis is derandomised
(the same examples on every run, in CI too) and sized so the whole module
takes about a minute.
"""

from __future__ import annotations

import itertools
from importlib import resources

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hostile_worker import Worker
from rasidctl.config.files import parse_yaml
from rasidctl.output.recording import COLUMNS

#: Peak RSS any example may reach [kB] (the longest trajectory allowed peaks
#: near 1 GB while it is planned; RLIMIT_AS of the worker is 3 GiB).
EXAMPLE_RSS_KB = 2_000_000

_FUZZ = settings(
    deadline=None, derandomize=True, database=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def fuzz(examples: int) -> settings:
    """The module's settings with ``examples`` examples (reproducible: derandomised)."""
    return settings(_FUZZ, max_examples=examples)


@pytest.fixture(scope="module")
def worker():
    with Worker() as running:
        yield running


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A fresh path for each example (hypothesis reuses the function's fixtures)."""
    folder = tmp_path_factory.mktemp("fuzz")
    counter = itertools.count()

    def new(suffix: str):
        return folder / f"example-{next(counter)}{suffix}"

    return new


def check(worker, argv):
    result = worker.run([str(a) for a in argv])
    assert result.problems() == [], result.describe()
    assert result.peak_rss_kb < EXAMPLE_RSS_KB, result.describe()
    return result


# --------------------------------------------------------------------------
# Hostile pieces
# --------------------------------------------------------------------------


def alias_bomb(levels: int) -> str:
    parts = ['&a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for k in range(1, levels):
        parts.append(f"&a{k} [" + ",".join([f"*a{k - 1}"] * 9) + "]")
    return "[" + ", ".join(parts) + "]"


#: YAML text that is hostile as a value (written verbatim into a document).
RAW_VALUES = [
    "9" * 5000, "-" + "1" * 100, "0x" + "f" * 80, "1e400", "-1e400", ".nan", ".inf", "1e-400",
    "[" * 3000 + "]" * 3000, "{a: " * 50 + "1" + "}" * 50, alias_bomb(9), alias_bomb(4),
    "*undefined", "!!python/object:os.system {}", "!!binary aGVsbG8=", "!!set {a, b}",
    '"\\0"', '"/dev/tty\\0S0"', '"a\\nb"', "2001-12-14t21:59:43.10-05:00", "'" + "x" * 5000 + "'",
    "[1, 2", "{? [1, 2]: 3}", "&r [*r]", "<<: {a: 1}", "!!omap [a: 1]", "~", "''", "1_000", "0o777", "1:20:30",
]
SPECIAL_FLOATS = [0.0, -0.0, -1.0, 1e-300, 5e-324, 1e300, 1.7e308, -1e300, 1e-12, 1e12, 0.055, 600.0, 601.0]
SPECIAL_INTS = [0, -1, 1, 2, 16, 17, 100_000, 100_001, 2**31, 2**63, 10**30, 10**64]
SPECIAL_TEXT = ["", " ", "\0", "a\nb", "x" * 5000, "/dev/zero", "/dev/tty\0", "zoh", "poles", "warn", "${HOME}",
                "é" * 2100]


class Raw(str):
    """YAML text to be written verbatim in place of a value."""


def mostly(good, hostile, odds: int = 4):
    """``good`` about ``odds`` times in ``odds + 1``, else ``hostile``: most
    examples then get past the first check and reach the deeper ones.
    (``sampled_from`` picks about uniformly; integers would favour the ends.)"""
    return st.sampled_from(range(odds + 1)).flatmap(lambda pick: hostile if pick == odds else good)


scalars = st.one_of(
    st.none(), st.booleans(),
    st.integers(-(10**6), 10**6), st.sampled_from(SPECIAL_INTS),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(SPECIAL_FLOATS),
    st.text(max_size=20), st.sampled_from(SPECIAL_TEXT),
    st.sampled_from(RAW_VALUES).map(Raw),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12,
)


def dump(document) -> str:
    """YAML text of ``document``, with each :class:`Raw` written verbatim."""
    raws: list = []

    def replace(node):
        if isinstance(node, Raw):
            raws.append(str(node))
            return f"__RAW{len(raws) - 1}__"
        if isinstance(node, dict):
            return {replace(k) if isinstance(k, Raw) else k: replace(v) for k, v in node.items()}
        if isinstance(node, list):
            return [replace(v) for v in node]
        return node

    text = yaml.safe_dump(replace(document), sort_keys=False, allow_unicode=True, width=10**6)
    for index, raw in enumerate(raws):
        text = text.replace(f"__RAW{index}__", raw)
    return text


DEFAULTS_TEXT = resources.files("rasidctl.config").joinpath("defaults.yaml").read_text(encoding="utf-8")
DEFAULTS = parse_yaml(DEFAULTS_TEXT, "defaults")


def paths(node, prefix=()):
    """Every key path of ``node`` (sections and leaves)."""
    out = []
    if isinstance(node, dict):
        for key, value in node.items():
            out.append(prefix + (key,))
            out.extend(paths(value, prefix + (key,)))
    return out


DEFAULT_PATHS = paths(DEFAULTS)
ODD_KEYS = ["m3", "", "?", "plant", "presets", "1", "x" * 200, "a\nb", "null", "true", "<<", "55mm"]


FACTORS = [0.0, -1.0, 1e-300, 1e-9, 1e-3, 0.1, 0.5, 0.9, 1.1, 2.0, 10.0, 1e3, 1e9, 1e300]


def _leaf(document, path):
    node = document
    for key in path:
        node = node.get(key) if isinstance(node, dict) else None
    return node


LEAF_PATHS = [p for p in DEFAULT_PATHS if not isinstance(_leaf(DEFAULTS, p), dict)]


def _scaled(value, factor):
    """A default value scaled (numbers, element-wise in lists): plausible-to-absurd physics."""
    if isinstance(value, bool) or value is None:
        return value
    if isinstance(value, int):
        return int(value * factor) if abs(value * factor) < 1e18 else value * factor
    if isinstance(value, float):
        return value * factor
    if isinstance(value, list):
        return [_scaled(v, factor) for v in value]
    return value


@st.composite
def mutated_defaults(draw):
    """defaults.yaml with 1-3 keys scaled, replaced, deleted, added or wrapped."""
    import copy

    document = copy.deepcopy(DEFAULTS)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(mostly(st.sampled_from(LEAF_PATHS), st.sampled_from(DEFAULT_PATHS)))
        parent = _leaf(document, path[:-1])
        if not isinstance(parent, dict):
            continue
        op = draw(st.sampled_from(["scale", "scale", "scale", "replace", "replace", "delete", "add", "wrap"]))
        key = path[-1]
        if op == "scale" and key in parent:
            parent[key] = _scaled(parent[key], draw(st.sampled_from(FACTORS)))
        elif op == "replace":
            parent[key] = draw(values)
        elif op == "delete":
            parent.pop(key, None)
        elif op == "add":
            parent[draw(st.sampled_from(ODD_KEYS))] = draw(values)
        elif key in parent:
            parent[key] = [parent[key]] * draw(st.integers(0, 3))
    return dump(document)


@st.composite
def spliced_defaults(draw):
    """defaults.yaml text with hostile text spliced in at a line, or cut short."""
    lines = DEFAULTS_TEXT.splitlines(keepends=True)
    at = draw(st.integers(0, len(lines)))
    piece = draw(st.one_of(
        st.sampled_from(RAW_VALUES).map(lambda raw: f"extra: {raw}\n"),
        st.sampled_from(RAW_VALUES).map(lambda raw: f"  m1: {raw}\n"),
        st.sampled_from(["? [1, 2]\n: 3\n", "\0\n", "\t\n", "%YAML 1.1\n---\n", "--- |\n  text\n", "...\n",
                         "plant:\n  m1: 1\n", "&a plant: *a\n"]),
        st.text(max_size=40),
    ))
    if draw(st.booleans()):
        return "".join(lines[:at]) + piece + "".join(lines[at:])
    cut = draw(st.integers(0, len(DEFAULTS_TEXT)))
    return DEFAULTS_TEXT[:cut]


YAML_ALPHABET = st.sampled_from(list(":-[]{},&*!?|>'\"#%@`\\ \n\t.+eE0123456789abcxyz_") + ["\0", "é", "\ufeff"])
random_yaml = st.text(YAML_ALPHABET, max_size=200)
random_documents = st.dictionaries(st.sampled_from(list(DEFAULTS) + ODD_KEYS), values, max_size=4).map(dump)


# --------------------------------------------------------------------------
# Configuration files: check-config FILE --trajectory 55mm
# --------------------------------------------------------------------------


@fuzz(25)
@given(text=random_yaml)
def test_fuzz_random_yaml_text(worker, files, text):
    path = files(".yaml")
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    check(worker, ["check-config", path])


@fuzz(25)
@given(text=random_documents)
def test_fuzz_random_yaml_documents(worker, files, text):
    path = files(".yaml")
    path.write_text(text, encoding="utf-8")
    check(worker, ["check-config", path])


@fuzz(200)
@given(text=st.one_of(mutated_defaults(), spliced_defaults()))
def test_fuzz_mutations_of_the_defaults(worker, files, text):
    path = files(".yaml")
    path.write_text(text, encoding="utf-8")
    check(worker, ["check-config", path])


PHYSICS_LEAVES = [p for p in LEAF_PATHS if p[0] in ("plant", "rates", "actuator", "pd", "design", "control",
                                                     "trajectory") and isinstance(_leaf(DEFAULTS, p), (int, float, list))]


@st.composite
def physics_of_the_defaults(draw):
    """defaults.yaml with 1-4 numbers (plant, rates, gains, weights, limits)
    scaled by a factor from 1e-12 to 1e12 or an absurd one."""
    import copy

    document = copy.deepcopy(DEFAULTS)
    for _ in range(draw(st.integers(1, 4))):
        path = draw(st.sampled_from(PHYSICS_LEAVES))
        factor = draw(mostly(st.sampled_from(range(-12, 13)).map(lambda e: 10.0**e) | st.floats(0.1, 10.0),
                             st.sampled_from(FACTORS), odds=3))
        parent = _leaf(document, path[:-1])
        parent[path[-1]] = _scaled(parent[path[-1]], factor)
    return dump(document)


@fuzz(80)
@given(text=physics_of_the_defaults(), command=st.sampled_from(["check-config", "design"]))
def test_fuzz_physics_of_the_defaults(worker, files, text, command):
    path = files(".yaml")
    path.write_text(text, encoding="utf-8")
    check(worker, ["check-config", path] if command == "check-config" else ["design", "--config", path])


@fuzz(10)
@given(data=st.binary(max_size=300))
def test_fuzz_binary_config_files(worker, files, data):
    path = files(".yaml")
    path.write_bytes(data)
    check(worker, ["check-config", path])


# --------------------------------------------------------------------------
# Trajectories: --trajectory strings, CSV references, --cycles
# --------------------------------------------------------------------------

SPECS = ["55mm", "0mm", "1000mm", "1001mm", "1e3mm", "-5mm", "55.5mm", "mm", "", "9" * 400 + "mm", "x" * 5000,
         "a\0b", "/dev/zero", "/dev/null.csv", "55MM", "/", ".csv", "~/x.csv"]


@fuzz(25)
@given(spec=st.one_of(
    st.sampled_from(SPECS),
    st.from_regex(r"\A[0-9]{1,12}(\.[0-9]{1,6})?mm\Z"),
    st.text(max_size=30),
))
def test_fuzz_trajectory_strings(worker, spec):
    check(worker, ["check-config", "--trajectory", spec])


hostile_csv_fields = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "1e308", "1e9", "", " ", "x", "1" * 200_000, '"1,2"', '"', "0x10", "1_0",
                     "\0", "2", "-11", "1e-320"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)
def poison(draw, rows, hostile):
    """About every other file: one field of ``rows`` replaced by a hostile one."""
    if rows and draw(st.booleans()):
        row = draw(st.sampled_from(range(len(rows))))
        column = draw(st.sampled_from(range(len(rows[row])))) if rows[row] else 0
        rows[row][column:column + 1] = [draw(hostile)]
    if rows and draw(st.sampled_from(range(10))) == 9:  # a row too short or too long
        row = draw(st.sampled_from(range(len(rows))))
        rows[row] = rows[row][: draw(st.integers(0, len(rows[row]) + 2))] + ["0"] * draw(st.integers(0, 2))
    return rows


@st.composite
def reference_csv(draw):
    header = draw(mostly(st.sampled_from(["t,x_d,v_d,a_d", "t, x_d, v_d, a_d"]),
                         st.sampled_from(["t,x_d,v_d", "x_d,t,v_d,a_d", "", "t,x_d,v_d,a_d,", "\ufefft,x_d,v_d,a_d"])))
    rows, t = [], 0.0
    for _ in range(draw(st.integers(0, 25))):
        rows.append([repr(t)] + [repr(draw(st.floats(-0.06, 0.06))) for _ in range(3)])
        t += draw(mostly(st.floats(1e-6, 0.01), st.sampled_from([0.0, -1.0, 1e-12, 1e-7, 1e9, 601.0, 599.0]), odds=19))
    rows = poison(draw, rows, hostile_csv_fields)
    ending = draw(st.sampled_from(["\n", "\r\n", ""]))
    return header + "\n" + "\n".join(",".join(row) for row in rows) + ending


@fuzz(80)
@given(text=reference_csv())
def test_fuzz_csv_reference_files(worker, files, text):
    path = files(".csv")
    path.write_text(text, encoding="utf-8")
    check(worker, ["check-config", "--trajectory", path])


@fuzz(15)
@given(cycles=st.one_of(
    st.integers(-3, 2).map(str), st.integers(10**4, 10**12).map(str),
    st.sampled_from(["1e6", "", "nan", "9" * 5000, "0x10", "-0", " 2", "2.5", "10001", "1000"]),
))
def test_fuzz_cycles_flag(worker, cycles):
    check(worker, ["simulate", "--level", "1", "--trajectory", "20mm", "--cycles", cycles])


# --------------------------------------------------------------------------
# Recordings: plot FILE -o OUT
# --------------------------------------------------------------------------

hostile_record_fields = st.one_of(
    st.sampled_from(["nan", "inf", "1e308", "-1e13", "1e12", "", "abc", "1" * 200_000, "0x1", '"', "\0", "1e-320"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)
OUTPUTS = mostly(st.sampled_from(["out.svg", "out.pdf", "out.png", "out.PNG", "a$\\b{$.svg"]),
                 st.sampled_from(["out.xyz", "out", "dir.png", "deep/x.svg", ".png", "out.pgf"]), odds=3)


@st.composite
def recording(draw):
    header = list(COLUMNS)
    choice = draw(st.sampled_from(range(8)))
    if choice == 1:
        header = draw(st.permutations(COLUMNS))
    elif choice == 2:
        header = header + draw(st.lists(st.sampled_from(["phase", "encoder", "t", "", "é", "x" * 100]), max_size=3))
    elif choice == 3:
        header = draw(st.lists(st.sampled_from(list(COLUMNS) + ["", "q"]), max_size=12))
    rows = []
    for k in range(draw(st.integers(0, 30))):
        rows.append([repr(k * 0.001)] + [draw(st.one_of(st.floats(-0.1, 0.1).map(repr), st.integers(0, 2**32).map(str)))
                                         for _ in range(len(header) - 1)])
    rows = poison(draw, rows, hostile_record_fields)
    return "\n".join(",".join(row) for row in [header] + rows) + "\n"


@fuzz(100)
@given(text=recording(), output=OUTPUTS)
def test_fuzz_recordings_for_plot(worker, files, text, output):
    path = files(".csv")
    path.write_text(text, encoding="utf-8")
    out_dir = files("-out")
    out_dir.mkdir()
    (out_dir / "dir.png").mkdir()
    result = check(worker, ["plot", path, "-o", out_dir / output])
    if result.code == 0:
        assert (out_dir / output).is_file() and (out_dir / output).stat().st_size > 0
