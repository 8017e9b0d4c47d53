"""Answer quality: per-session reliability, the study's exclusion rules, agreement across
sessions (Krippendorff's α). See docs/quality.md.

ε is core's answer model (`core.sysid.queries.AnswerModelFit`: "prefer the shown
candidate nearest φ; with probability ε another") fitted on every answered preference
except practice, under the hypothesis the simulation knows to hold (φ in the true
candidate's cell), plus the feedback steps whose verdict is known; catch accuracy counts
only the catch queries, whose answer is obvious to a person.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Hashable, Sequence
from statistics import median

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from core.humans.base import PreferenceAnswer
from core.sysid.queries import AnswerModelFit
from server.models import Answer, Query, Study, StudySession
from server.payloads import PreferenceTruth
from server.schemas import (
    EpsilonPublic,
    SessionQualityPublic,
    StudyConfig,
    StudyQualityPublic,
)
from server.services.known_answers import answered_as_expected, expected_answer
from server.services.studies import candidate_values, study_config
from server.statuses import AnswerKind, QueryKind, QueryRole, SessionStatus

Pair = tuple[Query, Answer]

EPS_PRIOR = (0.5, 0.5)
"""Jeffreys' Beta prior on ε: a report should not lean toward any rate (core's fit for
choosing queries starts from Beta(1, 9), mean 0.1, to keep early answers in check)."""
INTERVAL = 0.95


def answered(db: Session, session_ids: Sequence[str]) -> dict[str, list[Pair]]:
    """Each session's answered queries with their answers, in the order asked."""
    out: dict[str, list[Pair]] = defaultdict(list)
    rows = db.execute(
        select(Query, Answer)
        .join(Answer, Answer.query_id == Query.id)
        .where(Query.session_id.in_(session_ids))
        .order_by(Query.session_id, Query.seq)
    ).all()
    for q, a in rows:
        out[q.session_id].append((q, a))
    return out


def catch_record(
    pairs: Sequence[Pair], values: Sequence[float], true_phi: float | None
) -> tuple[int, int]:
    """(passed, failed) over the catch queries with a known answer."""
    passed = failed = 0
    for q, a in pairs:
        if q.role != QueryRole.CATCH:
            continue
        expected = expected_answer(q, values, true_phi)
        if expected is None:
            continue
        if answered_as_expected(q, a, expected):
            passed += 1
        else:
            failed += 1
    return passed, failed


def rule_broken(cfg: StudyConfig, passed: int, failed: int) -> str | None:
    """The exclusion rule a catch record breaks, in words, or None."""
    rules = cfg.quality
    if rules.max_failed_catches is not None and failed >= rules.max_failed_catches:
        return (
            f"{failed} failed catch {'query' if failed == 1 else 'queries'} "
            f"(the study screens out at {rules.max_failed_catches})"
        )
    n = passed + failed
    low = rules.min_catch_accuracy
    if low is not None and n >= rules.min_catches and passed / n < low:
        return f"catch accuracy {passed}/{n} below the study's {low:.0%}"
    return None


def screen(db: Session, session: StudySession) -> str | None:
    """The rule `session`'s answers so far break (called as each catch is answered)."""
    cfg = study_config(session.study)
    pairs = answered(db, [session.id])[session.id]
    return rule_broken(cfg, *catch_record(pairs, candidate_values(cfg), session.true_phi))


def _cell(values: Sequence[float], phi: float) -> int:
    """Candidate k's cell holds φ (cells end half-way to the neighbours)."""
    v = np.asarray(values, dtype=np.float64)
    return int(np.argmin(np.abs(v - phi)))


def _preference_answer(a: Answer) -> PreferenceAnswer:
    if a.kind == AnswerKind.CHOICE and a.choice is not None:
        return PreferenceAnswer.choose(a.choice)
    return PreferenceAnswer("tie" if a.kind == AnswerKind.TIE else "cant_tell")


def fit_epsilon(
    pairs: Sequence[Pair], values: Sequence[float], true_phi: float | None
) -> tuple[AnswerModelFit, int]:
    """Core's answer model fitted on `pairs` (practice left out) under the true cell, and
    how many answers bore on ε (choices; feedback steps with a known, non-zero verdict)."""
    fit = AnswerModelFit(eps_a=EPS_PRIOR[0], eps_b=EPS_PRIOR[1])
    belief = np.zeros(len(values))
    if true_phi is not None:
        belief[_cell(values, true_phi)] = 1.0
    n = 0
    for q, a in pairs:
        if q.role == QueryRole.PRACTICE:
            continue
        if q.kind == QueryKind.PREFERENCE:
            if true_phi is None:
                continue
            shown = PreferenceTruth.model_validate(q.truth).shown
            fit.update(belief, values, shown, _preference_answer(a))
            n += a.kind == AnswerKind.CHOICE
            continue
        expected = expected_answer(q, values, true_phi)
        if expected is None or not a.feedback:
            continue  # no obvious verdict, or a 0 (indifference, not a mistake)
        wrong = a.feedback != expected
        fit.eps_a += wrong
        fit.eps_b += not wrong
        n += 1
    return fit, n


def beta_interval(a: float, b: float, level: float = INTERVAL) -> tuple[float, float]:
    """The equal-tailed `level` interval of Beta(a, b), from its CDF on a fine grid."""
    x = np.linspace(0.0, 1.0, 4001)[1:-1]
    log_pdf = (a - 1.0) * np.log(x) + (b - 1.0) * np.log1p(-x)
    pdf = np.exp(log_pdf - log_pdf.max())
    cdf = np.cumsum(pdf)
    cdf /= cdf[-1]
    tail = (1.0 - level) / 2.0
    return float(np.interp(tail, cdf, x)), float(np.interp(1.0 - tail, cdf, x))


def _agreement(pairs: Sequence[Pair]) -> tuple[int, float | None]:
    """(repeats answered, share answered as the query they repeat was)."""
    by_id = {q.id: (q, a) for q, a in pairs}
    same = n = 0
    for q, a in pairs:
        src = by_id.get(str(q.payload.get("repeat_of"))) if q.role == QueryRole.REPEAT else None
        if src is None:
            continue
        n += 1
        same += _value(q, a) == _value(*src)
    return n, (same / n if n else None)


def _value(q: Query, a: Answer) -> Hashable:
    """An answer as a nominal value that holds across sessions and repeats: the chosen
    clip's content hash (or 'tie' / 'cant_tell'), or the verdict."""
    if q.kind == QueryKind.FEEDBACK:
        return a.feedback
    if a.kind == AnswerKind.CHOICE and a.choice is not None:
        return q.clips[a.choice].sha256
    return str(a.kind)


def _response_s(a: Answer) -> float | None:
    end = a.answered_at or a.received_at
    if a.shown_at is None or end is None:
        return None
    return max(0.0, (end - a.shown_at).total_seconds())


def session_quality(
    session: StudySession, cfg: StudyConfig, pairs: Sequence[Pair]
) -> SessionQualityPublic:
    values = candidate_values(cfg)
    data = [(q, a) for q, a in pairs if q.role != QueryRole.PRACTICE]
    passed, failed = catch_record(data, values, session.true_phi)
    fit, n_eps = fit_epsilon(data, values, session.true_phi)
    lo, hi = beta_interval(fit.eps_a, fit.eps_b)
    repeats, agreement = _agreement(data)
    prefs = [a for q, a in data if q.kind == QueryKind.PREFERENCE]
    times = [t for t in (_response_s(a) for _, a in data) if t is not None]
    return SessionQualityPublic(
        session_id=session.id,
        status=SessionStatus(session.status),
        answered=len(data),
        practice_answered=len(pairs) - len(data),
        catches=passed + failed,
        catches_passed=passed,
        catch_accuracy=passed / (passed + failed) if passed + failed else None,
        repeats=repeats,
        repeat_agreement=agreement,
        eps=EpsilonPublic(mean=fit.eps_a / (fit.eps_a + fit.eps_b), low=lo, high=hi, answers=n_eps),
        median_response_s=median(times) if times else None,
        cant_tell_share=(
            sum(a.kind == AnswerKind.CANT_TELL for a in prefs) / len(prefs) if prefs else None
        ),
        exclusion=rule_broken(cfg, passed, failed),
    )


def krippendorff_alpha(units: Sequence[Sequence[Hashable]]) -> float | None:
    """Krippendorff's α for nominal data: 1 - D_o / D_e over the pairable values (units
    with two or more); None when there is no disagreement to expect (D_e = 0)."""
    coincidence: dict[tuple[Hashable, Hashable], float] = defaultdict(float)
    for unit in units:
        m = len(unit)
        if m < 2:
            continue
        for i, c in enumerate(unit):
            for j, k in enumerate(unit):
                if i != j:
                    coincidence[(c, k)] += 1.0 / (m - 1)
    totals: dict[Hashable, float] = defaultdict(float)
    for (c, _), o in coincidence.items():
        totals[c] += o
    n = sum(totals.values())
    observed = sum(o for (c, k), o in coincidence.items() if c != k)
    expected = (n * n - sum(t * t for t in totals.values())) / (n - 1) if n > 1 else 0.0
    if expected <= 0.0 or math.isclose(expected, 0.0):
        return None
    return 1.0 - observed / expected


def shared_units(by_session: dict[str, list[Pair]]) -> list[list[Hashable]]:
    """Answers to queries whose clips are the same files across sessions (e.g. a fixed-φ
    study's catch pairs): one value per session per unit, practice left out."""
    units: dict[tuple[Hashable, ...], dict[str, Hashable]] = defaultdict(dict)
    for sid, pairs in by_session.items():
        for q, a in pairs:
            if q.role == QueryRole.PRACTICE or not q.clips:
                continue
            key = (q.kind, *sorted(c.sha256 for c in q.clips))
            units[key].setdefault(sid, _value(q, a))
    return [list(u.values()) for u in units.values() if len(u) >= 2]


def study_quality(db: Session, study: Study) -> StudyQualityPublic:
    cfg = study_config(study)
    sessions = db.scalars(
        select(StudySession)
        .where(StudySession.study_id == study.id)
        .order_by(StudySession.created_at)
    ).all()
    by_session = answered(db, [s.id for s in sessions])
    units = shared_units(by_session)
    return StudyQualityPublic(
        study_id=study.id,
        rules=cfg.quality,
        alpha=krippendorff_alpha(units),
        alpha_units=len(units),
        sessions=[session_quality(s, cfg, by_session.get(s.id, [])) for s in sessions],
    )
