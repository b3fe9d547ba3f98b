"""Protocol fuzzing (issue 11): mutations of the shipped protocols never give a traceback or a hang.

Each case mutates one of ``protocols/*.yaml`` (values replaced by random
numbers, text, huge, negative or non-finite values, keys deleted or
duplicated, random bytes, deep nesting, alias bombs) and runs it through
what ``studyrunner validate`` and ``plan`` do: :func:`load_protocol`, then
:func:`plan_session` when it loads. The only failures allowed are the
package's own (:class:`ProtocolError` with located one-line issues,
:class:`PlanError`); every case runs under a wall-clock limit
(``signal.setitimer``). A share of the cases also goes through the command
line (``main(["validate", ...])``, ``main(["plan", ...])``: exit 0 or 2, no
traceback) and, when invalid, through :func:`start_session`, which must
refuse before any folder exists.

The default run makes ``DEFAULT_EXAMPLES`` cases per strategy (280 in all);
``-m slow`` (run by CI) makes ``SLOW_EXAMPLES`` more (issue 11: at least 2000 in CI).
"""
from __future__ import annotations

import contextlib
import copy
import io
import re
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from data_schema.errors import ProtocolError
from data_schema.protocol import MAX_PLAN_DURATION_S, MAX_PLAN_TRIALS
from data_schema.protocol_io import load_protocol
from studyrunner.cli.main import main
from studyrunner.errors import PlanError
from studyrunner.planner import plan_session
from studyrunner.session import RunOptions, start_session

ROOT = Path(__file__).resolve().parents[2]
SOURCES = {p.stem: p.read_text(encoding="utf-8") for p in sorted((ROOT / "protocols").glob("*.yaml"))}
DATA = {name: yaml.safe_load(text) for name, text in SOURCES.items()}
CASE_LIMIT_S = 10.0
"""Wall-clock limit of one case (parse + validate + plan take milliseconds; a hang trips it)."""
DEFAULT_EXAMPLES = {"values": 60, "text": 80, "bytes": 120, "structure": 20}
"""Cases per strategy in the default run (a few seconds; a structure bomb costs up to 0.5 s)."""
SLOW_EXAMPLES = 1750
"""Cases of the ``slow`` run (CI runs it; issue 11 asks for at least 2000 in CI), 2030 with the default run's."""
ISSUE_LINE = re.compile(r"^(?P<file>.+?):(?P<line>\d+):(?P<col>\d+): (?P<path_and_message>.+)$")
"""``FILE:LINE:COL: field: message`` (a fuzzed key may hold spaces and colons, so the field is not split off)."""
FUZZ_SETTINGS = {
    "deadline": None,  # the case limit below is the deadline: wall clock, covering hangs
    "database": None,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large],
}

WEIRD_VALUES = st.one_of(
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from([0, -1, 1, 2**31, 2**63, 10**400, -(10**400)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, 5e-324, 1e-12, 1e12, 0.5, 100.0, 1000.0]),
    st.text(max_size=12),
    st.sampled_from(["1e308", "1.0e12", "nan", ".inf", "", "none", "dynamic", "S1", "calibration", "20Hz"]),
    st.booleans(),
    st.none(),
    st.lists(st.one_of(st.integers(-100, 100), st.floats(), st.text(max_size=4)), max_size=5),
    st.dictionaries(st.text(max_size=6), st.integers(-10, 10), max_size=3),
)
WEIRD_TOKENS = st.sampled_from([
    "1e308", "-1e308", "1.0e12", "1e-300", "1e999", ".nan", ".inf", "-.inf", "-0", "0", "-5", "0x10", "0o7",
    "1_000", "1:30", "2024-13-45", "2024-01-01", "!!int x", "!!float x", "!!bool maybe", "!!binary a", "!!set {a}",
    "*nowhere", "&a 1", "~", "''", '"\\x00"', "[", "{", "}", "99999999999999999999999999", "9" * 5000,
    "100000000", "1000", "10000", "86400.1", "0.001", "true", "null",
])


class CaseTimeout(BaseException):
    """A case ran past CASE_LIMIT_S (BaseException: no ``except Exception`` under test can swallow it)."""


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    def expire(signum: int, frame: Any) -> None:
        raise CaseTimeout(f"case still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _places(node: Any, path: tuple = ()) -> Iterator[tuple]:
    """Every path (keys and list indices) in the data, the root's children first."""
    if isinstance(node, dict):
        items = list(node.items())
    elif isinstance(node, list):
        items = list(enumerate(node))
    else:
        return
    for key, value in items:
        yield (*path, key)
        yield from _places(value, (*path, key))


def _parent(data: Any, path: tuple) -> Any:
    for part in path[:-1]:
        data = data[part]
    return data


@st.composite
def value_mutations(draw: st.DrawFn) -> bytes:
    """A shipped protocol with one to three values replaced, scaled, deleted, duplicated or nested deeply.

    Scaling keeps the type (a count stays a whole number), so many of these protocols are valid and
    reach the planner, some of them near or past a bound."""
    data = copy.deepcopy(DATA[draw(st.sampled_from(sorted(DATA)))])
    for _ in range(draw(st.integers(1, 3))):
        places = list(_places(data))
        if not places:
            break
        path = draw(st.sampled_from(places))
        parent, key = _parent(data, path), path[-1]
        action = draw(st.sampled_from(["replace", "replace", "scale", "scale", "delete", "duplicate", "nest"]))
        value = parent[key]
        if action == "scale" and isinstance(value, int | float) and not isinstance(value, bool):
            factor = draw(st.sampled_from([2, 3, 10, 100, 1000, 10**6]))
            parent[key] = value * factor if draw(st.booleans()) or isinstance(value, int) else value / factor
        elif action in ("replace", "scale"):
            parent[key] = draw(WEIRD_VALUES)
        elif action == "delete":
            del parent[key]
        elif action == "duplicate" and isinstance(parent, list):
            parent.insert(key, copy.deepcopy(parent[key]))
        elif action == "duplicate":
            parent[f"{key}_copy"] = copy.deepcopy(parent[key])
        else:
            depth = draw(st.integers(1, 200))
            nested: Any = parent[key]
            for _ in range(depth):
                nested = [nested]
            parent[key] = nested
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True).encode("utf-8")


@st.composite
def text_mutations(draw: st.DrawFn) -> bytes:
    """A shipped protocol's text with lines duplicated, deleted, re-indented or values replaced by odd tokens."""
    lines = SOURCES[draw(st.sampled_from(sorted(SOURCES)))].splitlines()
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(lines) - 1))
        action = draw(st.sampled_from(["token", "token", "duplicate", "delete", "indent", "dedent"]))
        if action == "token" and ": " in lines[i]:
            head = lines[i].split(": ", 1)[0]
            lines[i] = f"{head}: {draw(WEIRD_TOKENS)}"
        elif action == "duplicate":
            lines.insert(i, lines[i])
        elif action == "delete" and len(lines) > 1:
            del lines[i]
        elif action == "indent":
            lines[i] = "  " + lines[i]
        else:
            lines[i] = lines[i][2:] if lines[i].startswith("  ") else lines[i]
    return ("\n".join(lines) + "\n").encode("utf-8")


@st.composite
def byte_mutations(draw: st.DrawFn) -> bytes:
    """Random bytes inserted, overwritten or appended, or the file truncated at a random point."""
    raw = SOURCES[draw(st.sampled_from(sorted(SOURCES)))].encode("utf-8")
    at = draw(st.integers(0, len(raw)))
    action = draw(st.sampled_from(["insert", "overwrite", "truncate", "replace_all"]))
    noise = draw(st.binary(min_size=1, max_size=16))
    if action == "insert":
        return raw[:at] + noise + raw[at:]
    if action == "overwrite":
        return raw[:at] + noise + raw[at + len(noise):]
    if action == "truncate":
        return raw[:at]
    return draw(st.binary(max_size=256))


@st.composite
def structure_bombs(draw: st.DrawFn) -> bytes:
    """Deep nesting (lists, flow and block mappings) or alias expansion added to a shipped protocol."""
    raw = SOURCES[draw(st.sampled_from(sorted(SOURCES)))]
    depth = draw(st.integers(1, 1500))
    kind = draw(st.sampled_from(["lists", "maps", "block", "laughs", "merges"]))
    if kind == "lists":
        extra = "[" * depth + "1" + "]" * depth
    elif kind == "maps":
        extra = "{a: " * depth + "1" + "}" * depth
    elif kind == "block":
        extra = "".join("\n" + "  " * (k + 1) + "- " for k in range(min(depth, 400))) + "1"
    else:
        levels, width = draw(st.integers(1, 12)), draw(st.integers(1, 12))
        merge = kind == "merges"
        first = "{x: 1, y: 2}" if merge else "[" + ", ".join(["lol"] * width) + "]"
        refs = [", ".join([f"*a{i - 1}"] * width) for i in range(1, levels)]
        parts = [f"a0: &a0 {first}"] + [
            f"a{i}: &a{i} {{<<: [{r}]}}" if merge else f"a{i}: &a{i} [{r}]" for i, r in enumerate(refs, 1)]
        return (raw + "\n".join(parts) + "\n").encode("utf-8")
    field = draw(st.sampled_from(["description", "version", "seed", "study_id"]))
    return re.sub(rf"(?m)^{field}:.*$", lambda _: f"{field}: {extra}", raw, count=1).encode("utf-8")


def _check_issues(error: ProtocolError, path: Path) -> None:
    assert error.issues
    for issue in error.issues:
        text = str(issue)
        assert "\n" not in text
        assert ISSUE_LINE.match(text), text
        assert issue.file == str(path)
        assert issue.line >= 1
        assert issue.col >= 1


def _run_cli(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, err.getvalue()


def _check_cli(path: Path, valid: bool) -> None:
    code, err = _run_cli(["validate", str(path)])
    assert code == (0 if valid else 2)
    assert all(ISSUE_LINE.match(line) for line in err.splitlines()), err
    code, err = _run_cli(["plan", str(path), "--participant", "P01"])
    assert code in (0, 2)
    assert "Traceback" not in err


def check_case(raw: bytes, workdir: Path, route: str) -> None:
    """Load and plan ``raw`` as the commands do; only the package's own errors may come out."""
    path = workdir / "case.yaml"
    path.write_bytes(raw)
    with time_limit(CASE_LIMIT_S):
        try:
            loaded = load_protocol(path)
        except ProtocolError as error:
            _check_issues(error, path)
            valid = False
        else:
            valid = True
            try:
                plan = plan_session(loaded.protocol, "P01", protocol_sha256=loaded.sha256)
            except PlanError as error:
                assert "\n" not in str(error)
            else:
                sizes = [block.plan_size() for block in loaded.protocol.blocks]
                assert len(plan.trials) == sum(n for n, _ in sizes) <= MAX_PLAN_TRIALS
                assert plan.total_duration_s <= MAX_PLAN_DURATION_S * (1 + 1e-12)
        if route == "cli":
            _check_cli(path, valid)
        if route == "session" and not valid:
            data = workdir / "data"
            with pytest.raises(ProtocolError):
                start_session(path, "P01", RunOptions(data_dir=data, dry_run=True, display=False))
            assert not data.exists()


ROUTES = st.sampled_from(["library"] * 8 + ["cli", "session"])
MUTATIONS = {"values": value_mutations(), "text": text_mutations(), "bytes": byte_mutations(),
             "structure": structure_bombs()}


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.mark.parametrize("kind", sorted(MUTATIONS))
def test_mutated_protocols_fail_only_with_located_lines(kind, workdir):
    @settings(max_examples=DEFAULT_EXAMPLES[kind], **FUZZ_SETTINGS)
    @given(raw=MUTATIONS[kind], route=ROUTES)
    def run(raw: bytes, route: str) -> None:
        check_case(raw, workdir, route)

    run()


@pytest.mark.slow
@pytest.mark.long(150)
def test_many_more_mutated_protocols(workdir):
    @settings(max_examples=SLOW_EXAMPLES, **FUZZ_SETTINGS)
    @given(raw=st.one_of(*MUTATIONS.values()), route=ROUTES)
    def run(raw: bytes, route: str) -> None:
        check_case(raw, workdir, route)

    run()


def test_the_case_limit_stops_a_hang():
    with pytest.raises(CaseTimeout), time_limit(0.05):
        while True:
            pass
