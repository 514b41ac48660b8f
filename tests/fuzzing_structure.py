"""Structure fuzzing of the reading path: file BYTES (random bytes, encodings, invalid UTF-8, tabs and control
characters, nesting, YAML anchors and aliases, duplicate keys, sizes from a few bytes to a few MB) and
``--set`` texts, fed to ``load_scenario``, ``load_sweep`` and ``--set`` overrides. Shared by
``tests/test_fuzz_structure.py`` (bounded) and ``benchmarks/fuzz_structure.py`` (hundreds of examples).

The property: each input ends in a valid scenario (or sweep) or in a ScenarioError whose message starts with
the file, ``--set`` or a key path, within LIMIT_S seconds; never another exception, a hang or a crash.
"""

from __future__ import annotations

import contextlib
import signal
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from fuzzing import TOP_KEYS, check_key_path
from hypothesis import strategies as st

from ppc_mj.api import load_scenario
from ppc_mj.errors import ScenarioError
from ppc_mj.scenario.fields import decode, parse_yaml
from ppc_mj.studies.sweep import load_sweep

ROOT = Path(__file__).resolve().parents[1]
LIMIT_S = 5.0  # per example
SCENARIO = ROOT / "scenarios" / "scenario1_1khz.yaml"
SEEDS = {"scenario": SCENARIO.read_bytes(),
         "sweep": (ROOT / "scenarios" / "sweeps" / "pe_gamma.yaml").read_bytes().replace(
             b"scenario: ../pe_distributed.yaml", f"scenario: {ROOT / 'scenarios' / 'pe_distributed.yaml'}".encode())}
SWEEP_KEYS = {"scenario", "set", "samples", "seed", "vary", "variants", "--vary"}
CODECS = ("utf-16", "utf-16-le", "utf-16-be", "utf-32", "utf-32-le", "utf-32-be", "latin-1", "cp1252", "utf-8-sig")
SNIPPETS = ["\t", "\x00", "\x1b", "\x7f", "\x85", "\r", "\r\n", "\u2028", "\ufeff", "&a ", "*a", "*undefined ",
            "<<: *a\n", "!!python/object/apply:os.system ['true']", "!!binary AAAA", "!!set {a}", "!!float 1",
            "!!int x", "? ", "- ", "{", "[", "]]]", ": :", "'", '"', "%YAML 1.2\n", "%TAG ! x\n", "---\n",
            "...\n", "@", "`", "|", ">", "é", "\U0001f680", "\udcff", "1e999", ".inf", "-.nan", "0x" + "f" * 40,
            "9" * 500, "~", "null", "<<: {}\n", "<<: [1]\n"]
KEYS = ["duration", "timestep", "name", "spacecraft.count", "spacecraft.mass", "controller.gains.kp",
        "controller.type", "leader", "graph.neighbors", "faults", "spacecraft.0", "controller..x", "", ".", "a.b.c"]


def nested(depth: int, kind: str) -> str:
    if kind == "flow":
        return "[" * depth + "1" + "]" * depth
    if kind == "map":
        return "{a: " * depth + "1" + "}" * depth
    return "".join(f"{'  ' * k}a:\n" for k in range(depth)) + "  " * depth + "1\n"


def alias_bomb(levels: int, width: int) -> str:
    lines = ["b0: &b0 [x]"]
    for k in range(1, levels):
        lines.append(f"b{k}: &b{k} [{', '.join([f'*b{k - 1}'] * width)}]")
    return "\n".join(lines) + "\n"


def big(size: int, kind: str) -> str:
    if kind == "comment":
        return "#" + "x" * size + "\n"
    if kind == "list":
        return "pad: [" + ", ".join(["1.0"] * (size // 5)) + "]\n"
    return "name: " + "n" * size + "\n"


@st.composite
def _mutation(draw: Any, data: bytes) -> bytes:
    kind = draw(st.sampled_from(["random", "encode", "bad_utf8", "truncate", "insert", "duplicate", "nest",
                                 "bomb", "size", "chars"]))
    at = draw(st.integers(0, len(data)))
    if kind == "random":
        return draw(st.binary(max_size=512))
    if kind == "encode":
        text = data.decode("utf-8", "replace") + draw(st.sampled_from(["", "\né: ü\n", "\n# ÿ\n"]))
        return text.encode(draw(st.sampled_from(CODECS)), "replace")
    if kind == "bad_utf8":
        return data[:at] + draw(st.binary(min_size=1, max_size=4).map(lambda b: bytes(x | 0x80 for x in b))) + data[at:]
    if kind == "truncate":
        return data[:at]
    if kind == "insert":
        snippet = draw(st.sampled_from(SNIPPETS)).encode("utf-8", "surrogatepass")
        return data[:at] + snippet * draw(st.integers(1, 3)) + data[at:]
    if kind == "duplicate":
        lines = data.split(b"\n")
        k = draw(st.integers(0, len(lines) - 1))
        return b"\n".join(lines[:k + 1] + [lines[k]] + lines[k + 1:])
    if kind == "nest":
        depth = draw(st.integers(1, 200))
        value = nested(depth, draw(st.sampled_from(["flow", "map", "block"])))
        return data + f"\nextra: {value}\n".encode() if draw(st.booleans()) else value.encode()
    if kind == "bomb":
        bomb = alias_bomb(draw(st.integers(1, 12)), draw(st.integers(2, 12)))
        return (bomb + data.decode("utf-8", "replace")).encode()
    if kind == "size":
        size = draw(st.sampled_from([10, 1000, 100_000, 2 * 2**20, 4 * 2**20 - 100, 4 * 2**20 + 10]))
        return data + big(size, draw(st.sampled_from(["comment", "list", "name"]))).encode()
    chars = draw(st.text(st.characters(codec="utf-8", categories=["Cc", "Cf", "Zl", "Zp", "Zs"]), min_size=1,
                         max_size=8))
    return data[:at] + chars.encode() + data[at:]


@st.composite
def files(draw: Any) -> tuple[str, bytes]:
    """('scenario' or 'sweep', the bytes of a file): a shipped file through 1-3 mutations."""
    kind = draw(st.sampled_from(["scenario", "sweep"]))
    data = SEEDS[kind]
    for _ in range(draw(st.integers(1, 3))):
        data = draw(_mutation(data))
    return kind, data


VALUE_TEXTS = st.one_of(
    st.text(max_size=40),
    st.sampled_from(SNIPPETS),
    st.builds(nested, st.integers(1, 150), st.sampled_from(["flow", "map", "block"])),
    st.builds(alias_bomb, st.integers(1, 10), st.integers(2, 10)).map(lambda t: "{" + t.replace("\n", ", ") + "}"),
    st.builds(lambda n: "x" * n, st.sampled_from([1, 10_000, 2 * 2**20])),
)


@st.composite
def set_texts(draw: Any) -> tuple[str, bytes]:
    """('set', a --set text as UTF-8): key=value with odd keys and values, or any text."""
    if draw(st.booleans()):
        text = draw(st.text(max_size=60))
    else:
        text = f"{draw(st.sampled_from(KEYS) | st.text(max_size=12))}={draw(VALUE_TEXTS)}"
    return "set", text.encode("utf-8", "surrogatepass")


def cases() -> st.SearchStrategy[tuple[str, bytes]]:
    return st.one_of(files(), set_texts())


@contextlib.contextmanager
def time_bound(seconds: float) -> Iterator[None]:
    """A TimeoutError in the main thread after ``seconds`` (a hang in Python code ends as a failure)."""
    def expire(*_: Any) -> None:
        raise TimeoutError(f"no outcome within {seconds:g} s")

    old = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _keys(data: bytes, source: str) -> set[str]:
    """The top-level keys of a file that parses (they may start a message) and the scenario file a sweep
    names (a message about that file starts with it), else none."""
    try:
        raw = parse_yaml(decode(data, source), source)
    except ScenarioError:
        return set()
    if not isinstance(raw, dict):
        return set()
    named = raw.get("scenario")
    keys = {str(k) if str(k).isprintable() else repr(str(k))[1:-1] for k in raw}  # as messages show them
    return keys | ({str(Path(source).parent / named)} if isinstance(named, str) else set())


def run_case(case: tuple[str, bytes], limit: float = LIMIT_S) -> tuple[str, float]:
    """Apply the property to one case: ('valid' or 'refused', seconds). A wrong message, a slow outcome or
    any exception other than ScenarioError propagates."""
    kind, data = case
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        try:
            with time_bound(2 * limit):
                if kind == "set":
                    text = data.decode("utf-8", "surrogatepass")
                    roots = TOP_KEYS | {"--set", str(SCENARIO), text.split("=", 1)[0].strip().split(".")[0]}
                    load_scenario(SCENARIO, [text])
                else:
                    path = Path(tmp) / f"{kind}.yaml"
                    path.write_bytes(data)
                    roots = TOP_KEYS | {str(path), "scenario", "--set"} | (SWEEP_KEYS if kind == "sweep" else set())
                    (load_sweep if kind == "sweep" else load_scenario)(path)
            outcome = "valid"
        except ScenarioError as exc:
            outcome = "refused"
            if kind != "set":
                roots |= _keys(data, str(path))
            check_key_path(str(exc), roots)
        elapsed = time.perf_counter() - start
    assert elapsed < limit, f"{kind}: {outcome} after {elapsed:.1f} s (limit {limit:g} s)"
    return outcome, elapsed
