"""
What the predictor node counts for /diagnostics, as plain data (no rclpy).

It counts scenes received, predicted, dropped and missed, latencies, rejected vehicles and plans
by reason, history resets, vehicles left out of a prediction, errors.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

OK, WARN, ERROR = 0, 1, 2
"""diagnostic_msgs/DiagnosticStatus levels."""


def reason_kind(reason: str) -> str:
    """Return the kind a reason is counted by: its `kind` (nidm_ros.prediction.scene.Reason), or its text."""
    return getattr(reason, 'kind', reason)


@dataclass
class PredictorStatistics:
    """Totals since the start, and what happened in the current diagnostics period."""

    received: int = 0
    predicted: int = 0
    dropped: int = 0
    """Scenes never predicted because a newer one arrived first (stale)."""
    lost: int = 0
    """Scenes a publisher numbered but that never reached the node (a gap in its sequence numbers)."""
    missed_at_start: int = 0
    """Scenes a publisher sent before it matched the node (its first scene received was not its first)."""
    rejected: int = 0
    """Vehicles left out of their scene."""
    rejections: Counter = field(default_factory=Counter)
    last_rejection: str = ''
    resets: Counter = field(default_factory=Counter)
    last_reset: str = ''
    plans: int = 0
    plans_rejected: int = 0
    plans_unused: int = 0
    """Predictions made without the current plan (stale, for a vehicle not in the scene, ...)."""
    last_plan_problem: str = ''
    unpublished_reasons: Counter = field(default_factory=Counter)
    """Vehicles left out of a published prediction, by reason."""
    last_unpublished: str = ''
    errors: int = 0
    last_error: str = ''
    latencies: deque = field(default_factory=lambda: deque(maxlen=1000))
    """Receipt-to-publication seconds of the last 1000 predictions."""
    period: Counter = field(default_factory=Counter)
    """dropped / rejected / errors in the current period."""

    def scene(self, stamp: float, report: Any, stale: bool) -> None:
        """
        Count one scene.

        :param stamp: its stamp [s].
        :param report: the core's InputReport (rejected: id -> reason, reset: reason or '').
        :param stale: whether the previous scene was still waiting to be predicted (it is dropped).
        """
        self.received += 1
        for vehicle_id, reason in report.rejected.items():
            self.rejections[reason_kind(reason)] += 1
            self.last_rejection = f'scene at {stamp:.3f} s: vehicle {vehicle_id}: {reason}'
        self.rejected += len(report.rejected)
        self.period['rejected'] += len(report.rejected)
        if report.reset:
            self.resets[reason_kind(report.reset)] += 1
            self.last_reset = f'scene at {stamp:.3f} s: {report.reset}'
        if stale:
            self.dropped += 1
            self.period['dropped'] += 1

    def overflow(self, scenes: int) -> None:
        """Count scenes dropped unread because more than the inbox holds arrived at once."""
        self.received += scenes
        self.dropped += scenes
        self.period['dropped'] += scenes

    def missed(self, scenes: int, at_start: bool) -> None:
        """
        Count scenes that never reached the node.

        :param at_start: sent by a publisher before it matched the node (else lost on the way).
        """
        if scenes <= 0:
            return
        if at_start:
            self.missed_at_start += scenes
        else:
            self.lost += scenes
        self.period['missed' if at_start else 'lost'] += scenes

    def prediction(self, latency: float) -> None:
        """Count one published prediction [s from scene receipt]."""
        self.predicted += 1
        self.latencies.append(latency)

    def plan(self, problem: str) -> None:
        """Count one merge plan: its problem, '' if it was usable."""
        self.plans += 1
        if problem:
            self.plans_rejected += 1
            self.last_plan_problem = problem

    def plan_unused(self, problem: str) -> None:
        """Count a prediction made without the plan the planner sent, and why."""
        self.plans_unused += 1
        self.period['plans_unused'] += 1
        self.last_plan_problem = problem

    def unpublished(self, left_out: Mapping[int, str]) -> None:
        """Count vehicles left out of a published prediction (vehicle id -> reason)."""
        for vehicle_id, reason in left_out.items():
            self.unpublished_reasons[reason_kind(reason)] += 1
            self.last_unpublished = f'vehicle {vehicle_id}: {reason}'
        self.period['unpublished'] += len(left_out)

    def error(self, text: str) -> None:
        """Count an error: an exception while converting, updating or predicting."""
        self.errors += 1
        self.period['errors'] += 1
        self.last_error = text

    def status(self, extra: list[tuple[str, Any]]) -> tuple[int, str, list[tuple[str, Any]]]:
        """
        Return the level, message and key-value pairs of the period that ends now (and start the next).

        :param extra: pairs put first (model, checkpoint, ...).
        """
        latencies = np.asarray(self.latencies, np.float64) * 1000.0
        problems = []
        if self.period['errors']:
            problems.append(f'{self.period["errors"]} errors: {self.last_error}')
        if self.period['rejected']:
            problems.append(f'{self.period["rejected"]} vehicles rejected: {self.last_rejection}')
        if self.period['dropped']:
            problems.append(f'{self.period["dropped"]} stale scenes dropped')
        if self.period['lost']:
            problems.append(f'{self.period["lost"]} scenes lost before reaching the node')
        if self.period['missed']:
            problems.append(f'{self.period["missed"]} scenes sent before the publisher matched the node')
        if self.period['plans_unused']:
            problems.append(f'{self.period["plans_unused"]} predictions without the plan: {self.last_plan_problem}')
        if self.period['unpublished']:
            problems.append(f'{self.period["unpublished"]} vehicles left out of predictions: {self.last_unpublished}')
        level = ERROR if self.period['errors'] else WARN if problems else OK
        values = list(extra) + [
            ('scenes_received', self.received), ('scenes_predicted', self.predicted),
            ('scenes_dropped', self.dropped), ('scenes_lost', self.lost),
            ('scenes_missed_at_start', self.missed_at_start),
            ('latency_ms_p50', _quantile(latencies, 0.5)), ('latency_ms_p99', _quantile(latencies, 0.99)),
            ('latency_ms_max', _quantile(latencies, 1.0)),
            ('vehicles_rejected', self.rejected),
            ('rejections', '; '.join(f'{reason}: {n}' for reason, n in self.rejections.most_common())),
            ('last_rejection', self.last_rejection),
            ('history_resets', sum(self.resets.values())),
            ('resets', '; '.join(f'{reason}: {n}' for reason, n in self.resets.most_common())),
            ('last_reset', self.last_reset),
            ('plans_received', self.plans), ('plans_rejected', self.plans_rejected),
            ('plans_unused', self.plans_unused), ('last_plan_problem', self.last_plan_problem),
            ('vehicles_unpublished', sum(self.unpublished_reasons.values())),
            ('unpublished', '; '.join(f'{reason}: {n}' for reason, n in self.unpublished_reasons.most_common())),
            ('last_unpublished', self.last_unpublished),
            ('errors', self.errors), ('last_error', self.last_error),
        ]
        self.period.clear()
        return level, '; '.join(problems) or 'ok', values


def _quantile(values: np.ndarray, q: float) -> str:
    return f'{np.quantile(values, q):.1f}' if len(values) else ''


__all__ = ['ERROR', 'OK', 'PredictorStatistics', 'WARN', 'reason_kind']
