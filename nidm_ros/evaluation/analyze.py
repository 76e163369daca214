"""
Analyze a recording of the prediction service: the quality of the predictions it published.

From a bag holding /nidm/scene, /nidm/ground_truth and one or more PredictionArray topics
(recorded by the evaluator node, or by `ros2 bag record`):

- RWSE of position and speed against the horizon: point h of a prediction made from the scene
  stamped t (point 0 is that scene's state) is compared with the same vehicle (ids never repeat)
  in the recorded scene stamped t + h · time_step; points without a recorded scene (bag cut,
  vehicle gone) are left out. The constant-speed extrapolation of the same vehicles from the same
  scenes is the reference.
- Collisions among the predicted rollouts: sample k of every vehicle of one prediction forms
  one joint rollout; it collides when two vehicles' footprints (length x 2 m) overlap at the same
  step (the simulator's test).
- Attention: ROC AUC of the predicted merger attention (mean over samples) against the
  simulator's true attention at the same time, over every predicted step (the weight of step h,
  from point h to h + 1, against the truth stamped t + h · time_step).
- IDM parameters: Spearman rank correlation between each driver's estimate (the mean over the
  samples, averaged over its predictions) and its true parameter, and how often the truth lies in
  the central 90 % of the samples (from its rank among them: 90 % when calibrated).
- The samples as a distribution, at 1, 3 and 5 s (over the predictions whose truth is recorded up
  to that time): minADE_K and minFDE_K, the miss rate (minFDE > 2 m), the share of truths outside
  the range of the samples beside its calibrated value 2/(K + 1), the KS distance of the rank
  histogram beside the band a calibrated predictor shows with the same counts, and the CRPS
  (nidm_ros.evaluation.calibration, the functions `nidm evaluate` uses).

Plots (PNG) and summary.json go to the output folder; a summary is printed. A bag cut by a
killed recorder is analyzed up to its last chunk, and the summary says what was cut; whatever
else the reader found wrong with the bag (a broken metadata.yaml, a type that disagrees with the
stored schema) is printed as a warning.
Only the model's own vehicles (method MODEL) enter RWSE, attention and parameters; every
predicted vehicle enters the collision check.

`nidm analyze` (nidm_ros.commands.analyze) prints and plots what `analyze` computes here.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from nidm_ros.evaluation import calibration
from nidm_ros.evaluation.metrics import collision_summary, rank_correlation, roc_auc, rwse
from nidm_ros.evaluation.recording import (
    load_recording,
    METHOD_MODEL,
    NANOSECONDS,
    PARAMETER_UNITS,
    RecordedPrediction,
    Recording,
    STAMP_TOLERANCE,
    truncation_text,
)
from nidm_ros.sim.config import IDM_PARAMETERS
from nidm_ros.sim.world import footprints_overlap, VEHICLE_WIDTH


@dataclass
class ModelAnalysis:
    """The numbers of one prediction topic."""

    topic: str
    model_name: str
    model_version: str
    predictions: int
    predicted_vehicles: int
    """(prediction, vehicle) pairs of the model's own vehicles."""
    horizon: list[float]
    """Time of each predicted step after the scene [s]."""
    rwse_position: list[float]
    rwse_speed: list[float]
    rwse_position_constant_speed: list[float]
    rwse_speed_constant_speed: list[float]
    matched: list[int]
    """Trajectories compared at each step."""
    collisions: dict[str, float]
    attention_auc: float
    attention_auc_first_step: float
    attention_points: int
    parameter_correlation: dict[str, float]
    parameter_drivers: int
    compute_time_ms: dict[str, float]
    sample_quality: dict[str, dict[str, Any]] = field(default_factory=dict)
    """quantity (position, speed) -> the calibration summary at each horizon (see `sample_quality_of`)."""
    parameter_coverage_90: dict[str, float] = field(default_factory=dict)
    """IDM parameter -> share of predictions whose true value lies in the samples' central 90 %."""
    roc: tuple[Sequence[float], Sequence[float]] = ((), ())
    """(false positive rates, true positive rates) of the attention's ROC curve (empty without one)."""
    parameter_pairs: dict[str, tuple[list[float], list[float]]] = field(default_factory=dict)


def _nan_rwse(predicted: NDArray, true: NDArray) -> tuple[NDArray, NDArray]:
    """RWSE per step over the trajectories whose truth exists at that step; and their counts."""
    m, n, steps = predicted.shape
    result, counts = np.full(steps, np.nan), np.zeros(steps, int)
    for h in range(steps):
        ok = np.isfinite(true[:, h]) & np.all(np.isfinite(predicted[:, :, h]), axis=1)
        counts[h] = int(ok.sum())
        if counts[h]:
            result[h] = rwse(predicted[ok][:, :, h:h + 1], true[ok][:, h:h + 1])[0]
    return result, counts


def _roc(scores: NDArray, labels: NDArray) -> tuple[list[float], list[float]]:
    if labels.all() or not labels.any():
        return [], []
    order = np.argsort(-scores, kind='stable')
    hits = labels[order]
    tpr = np.concatenate([[0.0], np.cumsum(hits) / hits.sum()])
    fpr = np.concatenate([[0.0], np.cumsum(~hits) / (~hits).sum()])
    keep = np.unique(np.linspace(0, len(tpr) - 1, min(len(tpr), 200)).astype(int))
    return fpr[keep].tolist(), tpr[keep].tolist()


class _StampIndex:
    """The recorded stamps of scenes or truths, to find the one at a predicted point's time."""

    def __init__(self, stamps: Any):
        self.stamps = np.array(sorted(stamps), dtype=np.int64)

    def find(self, stamp_ns: int, tolerance_ns: int) -> int | None:
        """Return the recorded stamp nearest stamp_ns, if within the tolerance."""
        if not len(self.stamps):
            return None
        i = int(np.searchsorted(self.stamps, stamp_ns))
        best = min((j for j in (i - 1, i) if 0 <= j < len(self.stamps)),
                   key=lambda j: abs(int(self.stamps[j]) - stamp_ns))
        return int(self.stamps[best]) if abs(int(self.stamps[best]) - stamp_ns) <= tolerance_ns else None


@dataclass
class Matched:
    """The model's own vehicles of one prediction topic, matched with the recorded truth."""

    position: NDArray[np.float64]
    """(P, K, H) the predicted positions of P (prediction, vehicle) pairs [m]."""
    speed: NDArray[np.float64]
    """(P, K, H) [m/s]."""
    true_position: NDArray[np.float64]
    """(P, H) the recorded truth, NaN where no scene was recorded at that time."""
    true_speed: NDArray[np.float64]
    constant_position: NDArray[np.float64]
    """(P, H) the constant-speed extrapolation from the same scene, NaN where the scene lacks the vehicle."""
    constant_speed: NDArray[np.float64]
    vehicle: NDArray[np.int64]
    """(P,) the vehicle of each pair (ids never repeat)."""
    theta: NDArray[np.float64] | None
    """(P, K, 5) each sample's IDM parameters, or None."""
    collided: NDArray[np.bool_]
    """(predictions, K) sample k of a prediction, every vehicle together, collided."""
    attention: tuple[list[float], list[bool], list[float], list[bool]]
    """Scores and labels over every predicted step, and over the first step only."""
    estimates: dict[int, list[NDArray[np.float64]]]
    """Vehicle id -> its θ_IDM estimates (the mean over the samples), one per prediction."""


def _joint_collisions(p: RecordedPrediction, scene: dict) -> NDArray[np.bool_] | None:
    """(K,) whether sample k of every vehicle of one prediction, together, overlaps somewhere."""
    if not p.vehicles or any(v.position.shape != p.vehicles[0].position.shape for v in p.vehicles):
        return None
    k, h = p.vehicles[0].position.shape
    position = np.stack([v.position for v in p.vehicles], axis=-1)  # (K, H, V)
    lateral = np.stack([v.lateral if v.lateral is not None else
                        np.full((k, h), scene[v.vehicle_id].lateral if v.vehicle_id in scene else np.nan)
                        for v in p.vehicles], axis=-1)
    length = np.broadcast_to(np.array([v.length for v in p.vehicles]), position.shape)
    exists = np.isfinite(position) & np.isfinite(lateral)
    overlaps = footprints_overlap(np.nan_to_num(position), np.nan_to_num(lateral), length, exists,
                                  VEHICLE_WIDTH)  # (K, H, V)
    return np.asarray(overlaps.any(axis=(1, 2)))


def match(recording: Recording, topic: str) -> Matched:
    """Every model-driven vehicle of a topic's predictions, with its recorded future and truths."""
    predictions = recording.predictions[topic]
    scene_index, truth_index = _StampIndex(recording.scenes), _StampIndex(recording.truths)

    def at(index: _StampIndex, table: dict, p: RecordedPrediction, h: int) -> dict:
        """Return the scenes or truths stamped h time steps after the prediction's scene (empty if none)."""
        step_ns = round(p.step_duration * NANOSECONDS)
        stamp = index.find(p.stamp_ns + h * step_ns, round(STAMP_TOLERANCE * step_ns))
        return table.get(stamp, {}) if stamp is not None else {}

    steps = max((v.position.shape[1] for p in predictions for v in p.vehicles), default=0)
    samples = max((v.position.shape[0] for p in predictions for v in p.vehicles), default=0)
    rows: dict[str, list] = defaultdict(list)
    attention: tuple[list, list, list, list] = ([], [], [], [])
    estimates: dict[int, list[NDArray]] = defaultdict(list)
    collided = []
    for p in predictions:
        scene = at(scene_index, recording.scenes, p, 0)
        joint = _joint_collisions(p, scene)
        if joint is not None:
            collided.append(joint)
        later = [at(scene_index, recording.scenes, p, h + 1) for h in range(steps)]
        truths = [at(truth_index, recording.truths, p, h) for h in range(steps)]
        for v in p.vehicles:
            if v.method != METHOD_MODEL or v.position.shape != (samples, steps):
                continue
            track = [s.get(v.vehicle_id) for s in later]
            now = scene.get(v.vehicle_id)
            offsets = p.step_duration * np.arange(1, steps + 1)
            rows['position'].append(v.position)
            rows['speed'].append(v.speed)
            rows['true_position'].append([t.position if t else np.nan for t in track])
            rows['true_speed'].append([t.speed if t else np.nan for t in track])
            rows['constant_position'].append(now.position + now.speed * offsets if now else np.full(steps, np.nan))
            rows['constant_speed'].append(np.full(steps, now.speed if now else np.nan))
            rows['vehicle'].append(v.vehicle_id)
            rows['theta'].append(v.parameter_samples)
            if v.attention_merger is not None:
                _attention_points(v.attention_merger.mean(axis=0), truths, v.vehicle_id, attention)
            if v.parameters is not None and np.all(np.isfinite(v.parameters)):
                estimates[v.vehicle_id].append(v.parameters)
    arrays = {name: np.asarray(rows[name], np.float64) if rows[name] else np.zeros((0, samples, steps)[
        :3 if name in ('position', 'speed') else 2]) for name in (
        'position', 'speed', 'true_position', 'true_speed', 'constant_position', 'constant_speed')}
    theta = np.stack(rows['theta']) if rows['theta'] and all(t is not None for t in rows['theta']) else None
    return Matched(**arrays, vehicle=np.asarray(rows['vehicle'], np.int64), theta=theta,
                   collided=np.stack(collided) if collided else np.zeros((0, 0), bool), attention=attention,
                   estimates=estimates)


def _attention_points(mean_attention: NDArray, truths: list[dict], vehicle_id: int, out: tuple) -> None:
    """Add (score, label) of every step whose truth was recorded; step 0 also to the first-step lists."""
    for h, truth_at in enumerate(truths):
        truth = truth_at.get(vehicle_id)
        if truth is not None and math.isfinite(mean_attention[h]):
            out[0].append(mean_attention[h])
            out[1].append(truth.attention_merger > 0.5)
            if h == 0:
                out[2].append(mean_attention[h])
                out[3].append(truth.attention_merger > 0.5)


def sample_quality_of(predicted: NDArray, true: NDArray, dt: float) -> dict[str, Any]:
    """
    Score the samples as a distribution at 1, 3 and 5 s.

    Each time is scored over the predictions whose truth is recorded at every step up to it:
    minADE/minFDE, miss rate, outside share (and its calibrated value), rank KS (and a calibrated
    predictor's band with the same counts), CRPS.
    """
    samples = predicted.shape[1] if predicted.ndim == 3 else 0
    out: dict[str, Any] = {'samples': samples, 'calibrated_outside_share': calibration.calibrated_outside_share(
        samples) if samples else float('nan'), 'horizons': {}}
    for seconds in calibration.HORIZONS_S:
        h = int(round(seconds / dt)) - 1
        if samples < 2 or h >= predicted.shape[2]:
            continue
        ok = np.all(np.isfinite(true[:, :h + 1]), axis=1) & np.all(np.isfinite(predicted[:, :, :h + 1]), axis=(1, 2))
        if ok.sum() < 2:
            continue
        x, y = predicted[ok][:, :, :h + 1], true[ok][:, :h + 1]
        min_ade, min_fde = calibration.min_displacement(x, y, [h])
        histogram = calibration.rank_histogram(calibration.pit_ranks(x, y, [h]), samples)[0]
        band = calibration.calibrated_rank_ks(int(ok.sum()), samples, repeats=500)
        out['horizons'][f'{seconds:g}'] = {
            'predictions': int(ok.sum()), 'min_ade': float(min_ade.mean()), 'min_fde': float(min_fde.mean()),
            'miss_rate': float((min_fde > calibration.MISS_THRESHOLD).mean()),
            'outside_share': float(calibration.outside_range(x, y, [h]).mean()),
            'rank_ks': float(calibration.rank_ks(histogram)), 'calibrated_rank_ks': band.to_dict(),
            'crps': float(calibration.crps(x, y, [h]).mean())}
    return out


def _parameters(recording: Recording, matched: Matched) -> tuple[dict, dict, dict, int]:
    """Rank correlation of each driver's mean estimate with its truth, the θ coverage, the pairs, the drivers."""
    first_truth: dict[int, Any] = {}  # vehicle id -> its first DriverTruth (the parameters do not change)
    for stamp in sorted(recording.truths):
        for vehicle_id, truth in recording.truths[stamp].items():
            first_truth.setdefault(vehicle_id, truth)
    drivers = [(key, np.mean(values, axis=0)) for key, values in matched.estimates.items()]
    correlation, pairs, coverage = {}, {}, {}
    for j, name in enumerate(IDM_PARAMETERS):
        known = [(float(getattr(first_truth[v], name)), float(e[j])) for v, e in drivers if v in first_truth]
        true_values, estimated = [t for t, _ in known], [e for _, e in known]
        pairs[name] = (true_values, estimated)
        correlation[name] = rank_correlation(true_values, estimated) if len(known) >= 3 \
            and np.ptp(estimated) > 0 and np.ptp(true_values) > 0 else float('nan')
        if matched.theta is not None:
            has = np.array([v in first_truth for v in matched.vehicle])
            truth = np.array([float(getattr(first_truth[v], name)) for v in matched.vehicle[has]])
            if has.any():
                ranks = calibration.pit_ranks(matched.theta[has][:, :, j:j + 1], truth[:, None])
                histogram = calibration.rank_histogram(ranks, matched.theta.shape[1])
                coverage[name] = float(calibration.reliability(histogram, [0.9])[0, 0])
    return correlation, pairs, coverage, len(drivers)


def analyze_topic(recording: Recording, topic: str) -> ModelAnalysis:
    """Every number of one prediction topic (see the module docstring)."""
    predictions = recording.predictions[topic]
    m = match(recording, topic)
    steps = m.position.shape[2] if m.position.ndim == 3 else 0
    dt = predictions[0].step_duration if predictions else 0.1
    if len(m.position):
        rwse_position, matched = _nan_rwse(m.position, m.true_position)
        rwse_speed, _ = _nan_rwse(m.speed, m.true_speed)
        observed = np.isfinite(m.true_position)
        rwse_cs_position, _ = _nan_rwse(np.where(observed, m.constant_position, np.nan)[:, None], m.true_position)
        rwse_cs_speed, _ = _nan_rwse(np.where(observed, m.constant_speed, np.nan)[:, None], m.true_speed)
    else:
        rwse_position = rwse_speed = rwse_cs_position = rwse_cs_speed = np.full(steps, np.nan)
        matched = np.zeros(steps, int)
    correlation, pairs, coverage, drivers = _parameters(recording, m)
    scores, labels = np.asarray(m.attention[0], np.float64), np.asarray(m.attention[1], bool)
    times = np.asarray([p.compute_time for p in predictions]) * 1000.0
    return ModelAnalysis(
        topic=topic, model_name=predictions[0].model_name if predictions else '',
        model_version=predictions[0].model_version if predictions else '', predictions=len(predictions),
        predicted_vehicles=len(m.position), horizon=(dt * np.arange(1, steps + 1)).tolist(),
        rwse_position=np.asarray(rwse_position).tolist(), rwse_speed=np.asarray(rwse_speed).tolist(),
        rwse_position_constant_speed=np.asarray(rwse_cs_position).tolist(),
        rwse_speed_constant_speed=np.asarray(rwse_cs_speed).tolist(), matched=np.asarray(matched).tolist(),
        collisions=collision_summary(m.collided), attention_points=len(scores),
        attention_auc=roc_auc(scores, labels) if len(scores) else float('nan'),
        attention_auc_first_step=roc_auc(m.attention[2], m.attention[3]) if m.attention[2] else float('nan'),
        parameter_correlation=correlation, parameter_drivers=drivers, parameter_coverage_90=coverage,
        compute_time_ms={'p50': float(np.median(times)) if len(times) else float('nan'),
                         'p99': float(np.quantile(times, 0.99)) if len(times) else float('nan')},
        sample_quality={'position': sample_quality_of(m.position, m.true_position, dt),
                        'speed': sample_quality_of(m.speed, m.true_speed, dt)},
        roc=_roc(scores, labels), parameter_pairs=pairs)


def plot(analyses: list[ModelAnalysis], out: Path) -> list[Path]:
    """Draw rwse.png, collisions.png, attention.png and parameters.png into out; returns the files."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    files = []
    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    for a in analyses:
        for axis, values, reference, unit in ((axes[0], a.rwse_position, a.rwse_position_constant_speed, 'm'),
                                              (axes[1], a.rwse_speed, a.rwse_speed_constant_speed, 'm/s')):
            line, = axis.plot(a.horizon, values, label=f'{a.model_name} ({a.topic})')
            axis.plot(a.horizon, reference, '--', color=line.get_color(), alpha=0.6,
                      label='constant speed, same scenes')
            axis.set_xlabel('horizon [s]')
            axis.set_ylabel(f'RWSE [{unit}]')
    axes[0].set_title('position')
    axes[1].set_title('speed')
    axes[0].legend(fontsize=8)
    figure.tight_layout()
    files.append(out / 'rwse.png')
    figure.savefig(files[-1], dpi=110)
    plt.close(figure)

    figure, axis = plt.subplots(figsize=(5, 3.5))
    names = [f'{a.model_name}\n{a.topic}' for a in analyses]
    axis.bar(names, [a.collisions['rate_percent'] for a in analyses])
    for i, a in enumerate(analyses):
        axis.text(i, a.collisions['rate_percent'], f"{a.collisions['count']}/{a.collisions['rollouts']}",
                  ha='center', va='bottom', fontsize=8)
    axis.set_ylabel('rollouts with a collision [%]')
    axis.set_title('collisions among predicted rollouts')
    figure.tight_layout()
    files.append(out / 'collisions.png')
    figure.savefig(files[-1], dpi=110)
    plt.close(figure)

    figure, axis = plt.subplots(figsize=(4.5, 4.5))
    for a in analyses:
        if a.roc[0]:
            axis.plot(a.roc[0], a.roc[1], label=f'{a.model_name}: AUC {a.attention_auc:.3f}')
    axis.plot([0, 1], [0, 1], ':', color='grey')
    axis.set_xlabel('false positive rate')
    axis.set_ylabel('true positive rate')
    axis.set_title('merger attention vs ground truth')
    if any(a.roc[0] for a in analyses):
        axis.legend(fontsize=8)
    figure.tight_layout()
    files.append(out / 'attention.png')
    figure.savefig(files[-1], dpi=110)
    plt.close(figure)

    figure, axes = plt.subplots(1, len(IDM_PARAMETERS), figsize=(16, 3.4))
    for axis, name in zip(axes, IDM_PARAMETERS):
        for a in analyses:
            true_values, estimated = a.parameter_pairs.get(name, ([], []))
            if true_values:
                axis.scatter(true_values, estimated, s=12,
                             label=f'{a.model_name}: ρ {a.parameter_correlation[name]:.2f}')
        axis.set_xlabel(f'true {name} [{PARAMETER_UNITS[name]}]')
        axis.set_ylabel('estimated (mean over samples)')
        if axis.get_legend_handles_labels()[0]:
            axis.legend(fontsize=7)
    figure.tight_layout()
    files.append(out / 'parameters.png')
    figure.savefig(files[-1], dpi=110)
    plt.close(figure)
    return files


def _at(values: list[float], horizon: list[float], seconds: float) -> float:
    if not horizon:
        return float('nan')
    return values[int(np.argmin(np.abs(np.asarray(horizon) - seconds)))]


def summary_lines(recording: Recording, analyses: list[ModelAnalysis]) -> list[str]:
    """Return the printed summary."""
    episodes = f' in {len(recording.episodes)} episodes' if recording.episodes else ''
    lines = [f'{recording.path}: {len(recording.scenes)} scenes{episodes}, '
             f'{len(recording.truths)} ground truths, '
             f'{sum(len(p) for p in recording.predictions.values())} predictions on '
             f'{len(recording.predictions)} topics']
    cut = truncation_text(recording)
    if cut:
        lines.append(f'WARNING: {cut}')
    else:
        lines += [f'WARNING: {problem}' for problem in recording.problems]
    if recording.undecodable:
        lines.append(f'WARNING: {recording.undecodable} messages could not be decoded and were skipped')
    for a in analyses:
        lines.append(f'{a.topic}: {a.model_name} {a.model_version}, {a.predictions} predictions, '
                     f'{a.predicted_vehicles} predicted vehicles (model), compute time p50 '
                     f'{a.compute_time_ms["p50"]:.1f} ms, p99 {a.compute_time_ms["p99"]:.1f} ms')
        for seconds in (1.0, 3.0, 5.0):
            if a.horizon and seconds <= a.horizon[-1] + 1e-9:
                matched = a.matched[int(np.argmin(np.abs(np.asarray(a.horizon) - seconds)))]
                if not matched:
                    lines.append(f'  RWSE at {seconds:.0f} s: no recorded trajectory is this long')
                    continue
                lines.append(f'  RWSE at {seconds:.0f} s: position {_at(a.rwse_position, a.horizon, seconds):.2f} m '
                             f'(constant speed {_at(a.rwse_position_constant_speed, a.horizon, seconds):.2f} m), '
                             f'speed {_at(a.rwse_speed, a.horizon, seconds):.2f} m/s '
                             f'(constant speed {_at(a.rwse_speed_constant_speed, a.horizon, seconds):.2f} m/s), '
                             f'{matched} trajectories')
        c = a.collisions
        lines.append(f'  collisions among predicted rollouts: {c["count"]} of {c["rollouts"]} '
                     f'({c["rate_percent"]:.1f} %)')
        if np.isfinite(a.attention_auc):
            lines.append(f'  merger attention AUC: {a.attention_auc:.3f} over {a.attention_points} vehicle-steps '
                         f'(first step {a.attention_auc_first_step:.3f})')
        elif a.attention_points:
            lines.append(f'  merger attention AUC: undefined over {a.attention_points} vehicle-steps '
                         '(the true attention took one value only)')
        lines.append('  IDM parameters, rank correlation with the truth over '
                     f'{a.parameter_drivers} drivers: '
                     + ', '.join(f'{n} {r:.2f}' for n, r in a.parameter_correlation.items()))
        if a.parameter_coverage_90:
            lines.append('  IDM parameters, truth inside the central 90 % of the samples (calibrated: 90 %): '
                         + ', '.join(f'{n} {100 * c:.0f} %' for n, c in a.parameter_coverage_90.items()))
        lines += _quality_lines(a.sample_quality.get('position', {}))
    if not analyses:
        lines.append('no PredictionArray topic in the bag: nothing to score')
    return lines


def _quality_lines(quality: dict[str, Any]) -> list[str]:
    """Return the printed lines of the samples' quality (position)."""
    lines = []
    for seconds, q in quality.get('horizons', {}).items():
        band = q['calibrated_rank_ks']
        lines.append(f'  samples at {seconds} s ({q["predictions"]} predictions): minADE {q["min_ade"]:.2f} m, minFDE '
                     f'{q["min_fde"]:.2f} m, miss rate {100 * q["miss_rate"]:.0f} %, truth outside the samples '
                     f'{100 * q["outside_share"]:.0f} % '
                     f'(calibrated {100 * quality["calibrated_outside_share"]:.0f} %), '
                     f'rank KS {q["rank_ks"]:.2f} (calibrated {band["low"]:.2f}–{band["high"]:.2f}), '
                     f'CRPS {q["crps"]:.2f} m')
    return lines


def analyze(path: str | Path) -> tuple[Recording, list[ModelAnalysis]]:
    """Load a bag and analyze every prediction topic."""
    recording = load_recording(path)
    return recording, [analyze_topic(recording, topic) for topic in sorted(recording.predictions)]


__all__ = ['Matched', 'ModelAnalysis', 'analyze', 'analyze_topic', 'match', 'plot', 'sample_quality_of',
           'summary_lines', 'truncation_text']
