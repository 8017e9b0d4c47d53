"""Teachers from short spec strings, shared by experiments and the CLI.

Preference teachers:
    "perfect"                        ClosestCandidateTeacher(wrong_rate=0): the paper's
                                     faked human, the candidate closest to the true φ
    "wrong:0.25"                     ClosestCandidateTeacher(wrong_rate=0.25)
    "visible"                        ScriptedPreferenceTeacher(mistake_rate=0): judges
                                     what a person sees in the clips
    "visible:0.1", "mistake:0.1"     ScriptedPreferenceTeacher(mistake_rate=0.1)
    "bpref:beta=1,gamma=0.99,skip=0.0,equal=0.05,eps=0.1"
                                     BPrefTeacher; every key optional, beta may be "inf"
Feedback teachers:
    "perfect"                        ScriptedFeedbackTeacher()
    "mistake:0.1"                    ScriptedFeedbackTeacher(mistake_rate=0.1)
    "scripted:eps=0.1,indifference=0.2,delay=2"
                                     ScriptedFeedbackTeacher; every key optional
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from core.humans.feedback import ScriptedFeedbackTeacher
from core.humans.preference import (
    BPrefTeacher,
    ClosestCandidateTeacher,
    ScriptedPreferenceTeacher,
)

T = TypeVar("T")

_BPREF_KEYS = {
    "beta": "beta",
    "gamma": "gamma",
    "skip": "skip_threshold",
    "equal": "equal_threshold",
    "eps": "mistake_rate",
}
_FEEDBACK_KEYS = {"eps": "mistake_rate", "indifference": "indifference", "delay": "delay"}


def _number(spec: str, key: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"teacher spec {spec!r}: {key}={text!r} is not a number") from None


def _integer(spec: str, key: str, text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"teacher spec {spec!r}: {key}={text!r} is not an integer") from None


def _keywords(spec: str, body: str, keys: dict[str, str]) -> dict[str, str]:
    """Parse "k=v,k=v" into {constructor argument: raw value}."""
    out: dict[str, str] = {}
    for item in filter(None, (s.strip() for s in body.split(","))):
        key, sep, value = (part.strip() for part in item.partition("="))
        if not sep or not value:
            raise ValueError(f"teacher spec {spec!r}: expected key=value, got {item!r}")
        if key not in keys:
            raise ValueError(
                f"teacher spec {spec!r}: unknown key {key!r}, expected one of {sorted(keys)}"
            )
        if keys[key] in out:
            raise ValueError(f"teacher spec {spec!r}: key {key!r} given twice")
        out[keys[key]] = value
    return out


def _build(spec: str, make: Callable[[], T]) -> T:
    try:
        return make()
    except ValueError as err:
        if str(err).startswith("teacher spec"):
            raise
        raise ValueError(f"teacher spec {spec!r}: {err}") from None


PreferenceTeacherSpec = ClosestCandidateTeacher | ScriptedPreferenceTeacher | BPrefTeacher


def make_preference_teacher(spec: str) -> PreferenceTeacherSpec:
    """Build a preference teacher from a spec string (see the module docstring)."""
    name, _, body = spec.strip().partition(":")
    if name == "perfect" and not body:
        return ClosestCandidateTeacher()
    if name == "wrong":
        return _build(spec, lambda: ClosestCandidateTeacher(_number(spec, "wrong", body)))
    if name == "visible" and not body:
        return ScriptedPreferenceTeacher()
    if name in ("mistake", "visible"):
        return _build(spec, lambda: ScriptedPreferenceTeacher(_number(spec, "mistake", body)))
    if name == "bpref":
        kw = _keywords(spec, body, _BPREF_KEYS)
        return _build(spec, lambda: BPrefTeacher(**{k: _number(spec, k, v) for k, v in kw.items()}))
    raise ValueError(
        f"unknown preference teacher spec {spec!r}; expected 'perfect', 'wrong:W', "
        "'visible', 'visible:EPS' (or 'mistake:EPS') "
        "or 'bpref:beta=..,gamma=..,skip=..,equal=..,eps=..'"
    )


def make_feedback_teacher(spec: str) -> ScriptedFeedbackTeacher:
    """Build a feedback teacher from a spec string (see the module docstring)."""
    name, _, body = spec.strip().partition(":")
    if name == "perfect" and not body:
        return ScriptedFeedbackTeacher()
    if name == "mistake":
        return _build(spec, lambda: ScriptedFeedbackTeacher(_number(spec, "mistake", body)))
    if name == "scripted":
        kw = _keywords(spec, body, _FEEDBACK_KEYS)

        def make() -> ScriptedFeedbackTeacher:
            return ScriptedFeedbackTeacher(
                mistake_rate=_number(spec, "eps", kw.get("mistake_rate", "0")),
                indifference=_number(spec, "indifference", kw.get("indifference", "0")),
                delay=_integer(spec, "delay", kw.get("delay", "0")),
            )

        return _build(spec, make)
    raise ValueError(
        f"unknown feedback teacher spec {spec!r}; expected 'perfect', 'mistake:EPS' "
        "or 'scripted:eps=..,indifference=..,delay=..'"
    )
