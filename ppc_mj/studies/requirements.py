"""What a falsification searches against: a requirement on a run and its quantitative robustness (> 0
kept, <= 0 violated).

The default requirement is the prescribed envelope as the referee judges it from the true state at every
control instant: robustness = 1 - max over t, agents and axes of |xi_ij| (``max_abs_xi``), so the testbed's
verdict and the search agree. A requirement may instead be a Signal Temporal Logic formula over the run's
logged series (SIGNALS, at the log rate), e.g. ``always[0,60](max_abs_xi < 1)``, evaluated with RTAMT's
discrete-time offline monitor (Ničković and Yamaguchi, ATVA 2020), whose quantitative semantics give the
robustness at t = 0. A bound beyond the run's end is evaluated over what the run has.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ..errors import PPCError, ScenarioError
from ..maths.attitude import Array
from ..scenario.build import Scenario

ENVELOPE = "envelope"  # the default requirement's name
ENVELOPE_TEXT = "1 - max over t, agents and axes of the true |xi_ij| (the referee, at every control instant)"
STL_EXTRA = "pip install 'ppc_mj[stl]'"


def _max_abs(key: str) -> Callable[[Mapping[str, Array]], Array]:
    return lambda s: np.max(np.abs(s[key]), axis=(1, 2))


def _max_norm(key: str) -> Callable[[Mapping[str, Array]], Array]:
    return lambda s: np.max(np.linalg.norm(s[key], axis=-1), axis=1)


# The signals an STL requirement may name: one value per logged row, from the run's series.
SIGNALS: dict[str, tuple[str, Callable[[Mapping[str, Array]], Array]]] = {
    "max_abs_xi": ("max over agents and axes of the true |e_ij| / rho_ij", _max_abs("xi")),
    "max_abs_e": ("max over agents and axes of the true |e_ij|", _max_abs("e")),
    "norm_e": ("max over agents of the true |e_i| (Euclidean)", _max_norm("e")),
    "min_rho": ("min over agents and axes of rho_ij", lambda s: np.min(s["rho"], axis=(1, 2))),
    "max_abs_u": ("max over agents and axes of the commanded body torque |u_B| [N m]", _max_abs("u")),
    "norm_u": ("max over agents of |u_B,i| [N m]", _max_norm("u")),
    "max_abs_omega": ("max over agents and axes of the body rate |omega_B| [rad/s]", _max_abs("omega")),
}
# A chain's run: the same envelope and error signals, its command named as the joint torques tau.
CHAIN_SIGNALS: dict[str, tuple[str, Callable[[Mapping[str, Array]], Array]]] = {
    **{k: SIGNALS[k] for k in ("max_abs_xi", "max_abs_e", "norm_e", "min_rho")},
    "max_abs_tau": ("a chain's max over agents and joints of the commanded joint torque |tau| [N m]", _max_abs("u")),
    "norm_tau": ("a chain's max over agents of |tau_i| [N m]", _max_norm("u")),
}
ALL_SIGNALS = {**SIGNALS, **CHAIN_SIGNALS}  # the names a formula may use, before the run's kind is known


def signals(series: Mapping[str, Array], chain: bool = False) -> dict[str, Array]:
    """Every signal of SIGNALS (``chain``: CHAIN_SIGNALS) from a run's series (rows as logged)."""
    table = CHAIN_SIGNALS if chain else SIGNALS
    return {name: np.asarray(fn(series), dtype=float) for name, (_, fn) in table.items()}


def _rtamt() -> Any:
    """The rtamt module, or a PPCError saying how to get a working one."""
    try:
        import rtamt
    except ImportError:
        raise PPCError(f"--requirement: an STL requirement needs the rtamt monitor: {STL_EXTRA}") from None
    except Exception as exc:
        if "deserialize ATN" not in str(exc):
            raise
        from importlib.metadata import version  # rtamt's parser was generated for ANTLR 4.5-4.9

        raise PPCError(f"--requirement: rtamt cannot load its parser with antlr4-python3-runtime "
                       f"{version('antlr4-python3-runtime')} installed; it needs 4.5 to 4.9 (`pip install "
                       "antlr4-python3-runtime==4.7`, or a separate environment for ppc_mj)") from None
    return rtamt


def stl_available() -> str | None:
    """None if STL requirements can be evaluated here, else why not."""
    try:
        _rtamt()
    except PPCError as exc:
        return str(exc)
    return None


@dataclass(frozen=True)
class Requirement:
    """The envelope (``text`` None) or an STL formula over SIGNALS. Picklable: a worker parses its own."""

    text: str | None = None

    @property
    def name(self) -> str:
        return ENVELOPE if self.text is None else self.text

    def describe(self) -> str:
        return ENVELOPE_TEXT if self.text is None else f"STL over the logged series: {self.text}"

    def check(self) -> None:
        """Parse the formula now (before any run): a ScenarioError naming where it does not parse or which
        signal is unknown, a PPCError if no monitor can be loaded."""
        if self.text is not None:
            self._spec(0.01)

    def robustness(self, scn: Scenario, result: Any) -> float | None:
        """The requirement's robustness on a run; None where the run cannot be judged (no rows)."""
        if self.text is None:
            xi = result.metrics.get("max_abs_xi")
            return None if xi is None or not math.isfinite(xi) else 1.0 - float(xi)
        series = result.series
        if not len(series["t"]):
            return None
        values = signals(series, scn.is_chain)
        other = sorted(k for k in ALL_SIGNALS if k not in values and re.search(rf"\b{k}\b", self.text))
        if other:
            kind = f"{scn.agents_text}" if scn.is_chain else "spacecraft"
            raise ScenarioError(f"--requirement {self.text!r}: {', '.join(other)} is not a signal of runs of "
                                f"{kind}; theirs are {', '.join(values)}")
        return self.evaluate(np.asarray(series["t"], dtype=float), values, 1.0 / scn.log_rate)

    def evaluate(self, t: Array, values: Mapping[str, Array], period: float) -> float:
        """The STL robustness at t[0] of the signals ``values`` sampled at ``t`` (every ``period`` s)."""
        spec = self._spec(period)
        data = {"time": [float(x) for x in t], **{k: [float(x) for x in v] for k, v in values.items()}}
        data.update({k: [0.0] * len(t) for k in ALL_SIGNALS if k not in data})  # the other kind's: not in the formula
        out = spec.evaluate(data)
        return float(out[0][1])

    @cached_property
    def _specs(self) -> dict[float, Any]:
        return {}

    def _spec(self, period: float) -> Any:
        if period not in self._specs:
            self._specs[period] = self._parse(period)
        return self._specs[period]

    def _parse(self, period: float) -> Any:
        rtamt = _rtamt()
        spec = rtamt.StlDiscreteTimeSpecification()
        for name in ALL_SIGNALS:
            spec.declare_var(name, "float")
        spec.spec = self.text
        spec.set_sampling_period(period, "s", 0.1)
        root = logging.getLogger()
        level = root.level
        root.setLevel(logging.ERROR)  # rtamt warns on the root logger before it refuses an undeclared name
        try:
            spec.parse()
        except KeyError as exc:
            raise ScenarioError(f"--requirement {self.text!r}: unknown signal {exc.args[0]!r}; the run's signals "
                                f"are {', '.join(SIGNALS)} (a chain's: {', '.join(CHAIN_SIGNALS)})") from None
        except rtamt.RTAMTException as exc:
            where = str(exc).replace("RTAMT Exception: ", "").strip().splitlines()[0].split(" expecting")[0]
            raise ScenarioError(f"--requirement {self.text!r}: does not parse as STL at {where}") from None
        finally:
            root.setLevel(level)
        return spec

    def __getstate__(self) -> dict[str, Any]:
        return {"text": self.text}  # a parsed monitor stays where it was parsed

    def __setstate__(self, state: dict[str, Any]) -> None:
        object.__setattr__(self, "text", state["text"])
