"""
Joint closed-loop rollouts: a policy drives some vehicles of a scene, the world the rest.

The scene's batch of E worlds is repeated K times (sample-major within a world). At every step
the world finds every vehicle's leader and merger, its simulated drivers decide, scripts decide
for the vehicles they name (replayed accelerations, target speeds, merge decisions), the policy
acts for the vehicles it drives (B of them, B·K rows), and the world's compiled step
(`nidm_ros.sim.kernel`) moves everything, the braking limit included. Predicted vehicles
therefore react to each other, and the vehicles the world drives react to the predictions.
The closed-loop evaluation and the predictor both run this function.

How the policy acts is its own choice (nidm_ros.learning.policy): exported as a step network
and head, the whole rollout is one compiled call (`nidm_ros.prediction.kernel.rollout_compiled`);
with driver parameters for the world's own model, the world drives its rows; otherwise `act`
runs in torch at every step between two compiled calls. Tests hold the three equal where they
overlap.

A step network that runs for every row (the baselines') multiplies (rows, 128) by (128, 128) at
every step; in the compiled loop that is numba's BLAS (scipy's OpenBLAS), which on one thread
reached 13-14 GFLOP/s at these shapes where torch's own GEMM reached 18-25 on the same machine
(bench/bench_gemm.py). Above DENSE_COMPILED_MAX_ROWS rows such a policy therefore acts in torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
import torch

from nidm_ros.data.dataset import Scaler
from nidm_ros.data.features import N_FEATURES, TRACK_CHANNELS
from nidm_ros.learning.policy import DriverPolicy
from nidm_ros.learning.scene import observable
from nidm_ros.prediction import kernel
from nidm_ros.prediction.kernel import AUTHORS_COLLISION_DISTANCE, FeatureScale, MOBIL_DECIDES, Rows, Scripts
from nidm_ros.sim import kernel as world_kernel
from nidm_ros.sim.config import SimConfig
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.world import neighbour_array, TrafficState

DENSE_COMPILED_MAX_ROWS = 800
"""The most rows for which a policy whose step network runs for every row still takes the compiled loop.
Measured on a 2-core AMD EPYC (bench/bench_gemm.py): the paths took as long at 300-1200 rows,
depending on the model and the run; at 2400 rows torch's was 1.05-1.7x faster (the closed-loop
protocol runs 2100). NIDM's network runs only where the merger can be followed: it always takes
the compiled loop."""

__all__ = ['AUTHORS_COLLISION_DISTANCE', 'DENSE_COMPILED_MAX_ROWS', 'JointRollout', 'Scripts', 'feature_scale',
           'joint_rollout', 'no_scripts', 'warm_up']


@dataclass
class JointRollout:
    """Every world row's trajectory and the policy's outputs for its rows."""

    position: NDArray[np.float64]
    """(E·K, H, V) x after each step [m]."""
    speed: NDArray[np.float64]
    """(E·K, H, V) v after each step [m/s]."""
    accel: NDArray[np.float64]
    """(E·K, H, V) applied accelerations [m/s²]."""
    lateral: NDArray[np.float64]
    """(E·K, H, V) y after each step [m]."""
    headway: NDArray[np.float64]
    """(E·K, H, V) bumper gap to the vehicle ahead in the lane after each step, NaN without one [m]
    (zero without `safety`)."""
    collision: NDArray[np.bool_]
    """(E·K, H, V) footprint overlap (or the ramp's end passed in the ramp lane) after each step."""
    close_call: NDArray[np.bool_]
    """(E·K, H, V) the authors' collision criterion after each step (centre distance ≤ 3 m; without
    `safety`: False)."""
    attention: NDArray[np.float64] | None
    """(B·K, H, 2) the policy's (w_leader, w_merger) per step, or None."""
    idm_parameters: NDArray[np.float64] | None
    """(B·K, 5) θ_IDM per rollout, or None."""
    latent: NDArray[np.float64] | None
    """(B·K, d) latent sample per rollout, or None."""
    rows: NDArray[np.int64]
    """(B·K,) world row of each policy row (sample-major: driver b, sample k is b·K + k)."""
    cols: NDArray[np.int64]
    """(B·K,) vehicle slot of each policy row."""
    hard_braking: NDArray[np.int64]
    """(E·K, V) steps whose demanded acceleration was beyond the driver's b_safe."""
    beyond_limit: NDArray[np.int64]
    """(E·K, V) steps whose demanded acceleration was beyond the braking limit."""
    invalid: NDArray[np.int64]
    """(E·K, V) steps whose command (from the policy or a script) was not finite; the vehicle braked
    at the limit instead. Any non-zero count is a failure of the policy."""
    network_steps: int | None = None
    """Row-steps for which a compiled policy's step network ran (NIDM skips it where the merger is
    masked), or None."""
    path: str = ''
    """How the policy acted: 'compiled', 'world' or 'act'."""

    def of_policy(self, values: NDArray) -> NDArray:
        """(E·K, H, V) world values -> (B·K, H) values of the policy's rows."""
        return values[self.rows, :, self.cols]


def no_scripts(horizon: int, vehicles: int) -> Scripts:
    """Scripts that name nobody: every vehicle not driven by the policy follows its simulated driver."""
    nothing = np.full((1, horizon, vehicles), np.nan)
    return Scripts(accel=nothing, speed=nothing.copy(), merge=np.full((1, horizon, vehicles), MOBIL_DECIDES, np.int8))


def feature_scale(scaler: Scaler | None, sim_config: SimConfig) -> FeatureScale:
    """Return the kernel's standardization of a dataset scaler (None: the raw features, for policies that read none)."""
    if scaler is None:
        return FeatureScale(np.zeros(N_FEATURES), np.ones(N_FEATURES), np.zeros(N_FEATURES),
                            float(sim_config.road.ramp_end))
    return FeatureScale(np.asarray(scaler.feature_mean, np.float64), np.asarray(scaler.feature_std, np.float64),
                        np.asarray(scaler.fill, np.float64), float(sim_config.road.ramp_end))


def _per_world(scripts: Scripts, episodes: int, k: int, horizon: int, vehicles: int) -> Scripts:
    """Scripts of (1 or E, ≥ H, V) as the kernel takes them: one row for all worlds, or one per world."""
    arrays: list[NDArray[Any]] = []  # accel, speed, merge
    for values, dtype in ((scripts.accel, np.float64), (scripts.speed, np.float64), (scripts.merge, np.int8)):
        array = np.asarray(values, dtype=dtype)
        if array.ndim != 3 or array.shape[0] not in (1, episodes) or array.shape[1] < horizon \
                or array.shape[2] != vehicles:
            raise ValueError(f'scripts must be (1 or {episodes}, >= {horizon}, {vehicles}), got {array.shape}')
        array = array[:, :horizon]
        if array.shape[0] > 1:
            array = np.repeat(array, k, axis=0)
        arrays.append(np.ascontiguousarray(array))
    return Scripts(*arrays)


def joint_rollout(policy: DriverPolicy, scaler: Scaler | None, state: TrafficState, drivers: Drivers,
                  prev_accel: NDArray[np.float64], driven: NDArray[np.bool_], history: NDArray[np.float64],
                  samples: int, horizon: int, sim_config: SimConfig, scripts: Scripts | None = None,
                  generator: torch.Generator | None = None, progress: str | None = None, safety: bool = True,
                  compiled: bool = True, history_channels: NDArray[np.float64] | None = None,
                  world_parameters: NDArray[np.float64] | None = None,
                  policy_parameters_in_world: bool = False) -> JointRollout:
    """
    Roll a scene forward with the policy driving the `driven` vehicles, K samples each.

    :param policy: any DriverPolicy.
    :param scaler: the statistics the policy was trained with (None for a policy that reads no features).
    :param state: the scene now, arrays (E, V).
    :param drivers: parameters of the vehicles the world drives (and lengths of all).
    :param prev_accel: (E, V) every vehicle's acceleration at the previous step [m/s²].
    :param driven: (E, V) the vehicles the policy drives; B = driven.sum(), in np.nonzero order.
    :param history: (B, H_hist, 13) standardized features of the driven vehicles' histories.
    :param samples: K, sampled futures per driven vehicle.
    :param horizon: steps to roll out.
    :param scripts: replayed accelerations, target speeds and merge decisions, (1 or E, ≥ horizon, V)
        each (`no_scripts` by default).
    :param generator: the source of the policy's random draws (None: torch's global generator).
    :param progress: a label to show a progress bar with (the step-by-step path only).
    :param safety: compute headway and close_call (False leaves them zero: faster, for the predictor).
    :param compiled: let a policy that exports its step run inside the compiled loop where that is the
        faster path (False: `act`; see DENSE_COMPILED_MAX_ROWS).
    :param history_channels: (B, H_hist, len(TRACK_CHANNELS)) the same histories as raw channels, for
        policies that read them (`begin`'s channels; the unobservable ones are zeroed here).
    :param world_parameters: (E·K, V, len(DRIVER_PARAMETERS)) the parameters of the drivers the world
        drives in each sampled world (e.g. a merger drawn per sample); default: `drivers`' in every sample.
    :param policy_parameters_in_world: where the policy has θ_IDM (`idm_parameters`), the world sees each
        of its rows with that row's θ_IDM instead of `drivers`' (the world never drives those rows, but an
        on-ramp car's MOBIL judges with them how the follower it would cut in front of would brake).
    :return: the trajectories and the policy's outputs.
    """
    k = int(samples)
    n_episodes, n_vehicles = state.position.shape
    rows = _policy_rows(driven, k)
    n_rows = len(rows.world)
    scripts = _per_world(scripts or no_scripts(horizon, n_vehicles), n_episodes, k, horizon, n_vehicles)
    traffic, neighbours, prev = _sampled_worlds(state, drivers, prev_accel, k, sim_config, world_parameters)
    road, scale = world_kernel.Road.of(sim_config), feature_scale(scaler, sim_config)
    out = _outputs(n_episodes * k, horizon, n_vehicles, n_rows)
    world = (traffic, neighbours, road, scripts, prev, rows, scale)  # what every path rolls out

    dtype = next(policy.parameters(), torch.zeros((), dtype=torch.float32)).dtype  # the model's precision
    idm = latent = network_steps = None
    has_attention = n_rows > 0
    with torch.no_grad():
        channels = None if history_channels is None or not policy.reads_channels else \
            observable(torch.as_tensor(history_channels, dtype=dtype))
        begun = policy.begin(torch.as_tensor(history, dtype=dtype), k, generator=generator,
                             channels=channels) if n_rows else None
        own_parameters = policy.world_parameters(begun) if n_rows else None
        if n_rows and policy_parameters_in_world and own_parameters is None:
            theta = policy.idm_parameters(begun)  # (N, 5) or None
            if theta is not None:
                traffic.params[rows.world, rows.slot, :theta.shape[1]] = theta.double().numpy()
        compiled = compiled and not (policy.step_network_on_every_row and n_rows > DENSE_COMPILED_MAX_ROWS)
        step = policy.compiled(begun, horizon) if compiled and n_rows and own_parameters is None else None
        if not n_rows or own_parameters is not None:  # the world's own drivers (with the policy's parameters)
            if n_rows:
                _hand_to_world(policy, begun, own_parameters, traffic, neighbours, rows)
            path = 'world'
            _step_by_step(None, None, *world, out, safety, progress)
        elif step is not None:
            path = 'compiled'
            network_steps = int(kernel.rollout_compiled(*world, step.network, step.head, out, safety))
        else:
            path = 'act'
            has_attention = _step_by_step(policy, begun, *world, out, safety, progress)
        if n_rows:
            idm, latent = policy.idm_parameters(begun), policy.latent(begun)
    return JointRollout(position=out.position, speed=out.speed, accel=out.accel, lateral=out.lateral,
                        headway=out.headway, collision=out.collision, close_call=out.close_call,
                        attention=out.attention if has_attention else None,
                        idm_parameters=None if idm is None else idm.double().numpy(),
                        latent=None if latent is None else latent.double().numpy(), rows=rows.world, cols=rows.slot,
                        hard_braking=out.hard_braking, beyond_limit=out.beyond_limit, invalid=out.invalid,
                        network_steps=network_steps, path=path)


def _policy_rows(driven: NDArray[np.bool_], k: int) -> Rows:
    """(B·K,) world row and vehicle slot of each policy row, sample-major: driver b, sample k is row b·K + k."""
    ctrl_e, ctrl_v = np.nonzero(driven)
    return Rows(world=(ctrl_e[:, None] * k + np.arange(k)[None, :]).reshape(-1).astype(np.int64),
                slot=np.repeat(ctrl_v, k).astype(np.int64))


def _sampled_worlds(state: TrafficState, drivers: Drivers, prev_accel: NDArray[np.float64], k: int,
                    sim_config: SimConfig, world_parameters: NDArray[np.float64] | None
                    ) -> tuple[world_kernel.Traffic, NDArray[np.int64], NDArray[np.float64]]:
    """
    Repeat the scene's E worlds K times, sample-major, in the kernel's layout.

    :return: the traffic (E·K, V), its neighbours (E·K, V, 6) and the previous accelerations (E·K, V).
    """
    def repeat(values, dtype):  # (E, ...) -> (E·K, ...) sample-major, C order
        return np.ascontiguousarray(np.repeat(values, k, axis=0), dtype=dtype)

    traffic = world_kernel.Traffic(
        position=repeat(state.position, np.float64), speed=repeat(state.speed, np.float64),
        lateral=repeat(state.lateral, np.float64), lane=repeat(state.lane, np.int8),
        merge_state=repeat(state.merge_state, np.int8), attended=repeat(state.attended, np.int64),
        exists=repeat(drivers.exists, np.bool_), length=repeat(drivers.length, np.float64),
        params=repeat(drivers.parameter_matrix, np.float64) if world_parameters is None
        else np.array(world_parameters, dtype=np.float64, order='C'))  # a copy: the policy may write its rows
    neighbours = repeat(neighbour_array(state, drivers, sim_config), np.int64)
    return traffic, neighbours, repeat(prev_accel, np.float64)


def _outputs(worlds: int, horizon: int, n_vehicles: int, n_rows: int) -> kernel.Outputs:
    """Return the rollout's log, zeroed: (W, H, V) per world and step, (N, H, 2) attention, (W, V) counts."""
    shape = (worlds, horizon, n_vehicles)
    return kernel.Outputs(
        position=np.zeros(shape), speed=np.zeros(shape), accel=np.zeros(shape), lateral=np.zeros(shape),
        headway=np.zeros(shape), collision=np.zeros(shape, bool), close_call=np.zeros(shape, bool),
        attention=np.zeros((n_rows, horizon, 2)), hard_braking=np.zeros((worlds, n_vehicles), np.int64),
        beyond_limit=np.zeros((worlds, n_vehicles), np.int64), invalid=np.zeros((worlds, n_vehicles), np.int64))


def _hand_to_world(policy: DriverPolicy, begun, own_parameters, traffic: world_kernel.Traffic,
                   neighbours: NDArray[np.int64], rows: Rows) -> None:
    """
    Let the world's drivers drive the policy's rows with the policy's parameters (N, 8).

    They drive with its sticky yield state where it has one (a row that yields attends to its merger).
    """
    traffic.params[rows.world, rows.slot] = np.asarray(own_parameters, np.float64)
    yielding = policy.world_yielding(begun)
    if yielding is not None:  # the policy's own sticky yield state of its rows
        traffic.attended[rows.world, rows.slot] = np.where(
            yielding, neighbours[rows.world, rows.slot, world_kernel.MERGER], world_kernel.NO_VEHICLE)


def _step_by_step(policy: DriverPolicy | None, state, traffic, neighbours, road, scripts, prev, rows, scale, out,
                  safety: bool, progress: str | None) -> bool:
    """
    Roll out one step at a time: the compiled world around `policy.act` in torch.

    Without a policy, around nothing: the world's drivers drive the rows, every step in one compiled
    call (`kernel.rollout_world`) unless a progress bar is shown.

    :return: whether the policy reported attention.
    """
    nobody = Rows(np.zeros(0, np.int64), np.zeros(0, np.int64))
    if policy is None and not progress:
        kernel.rollout_world(traffic, neighbours, road, scripts, prev, rows, nobody, out, safety)
        return True
    worlds, horizon, n_vehicles = out.position.shape
    n_rows = len(rows.world)
    decisions = world_kernel.decisions_like((worlds, n_vehicles))
    controlled, commands = np.zeros((worlds, n_vehicles), bool), np.zeros((worlds, n_vehicles))
    channels, features = np.zeros((n_rows, len(TRACK_CHANNELS))), np.zeros((n_rows, N_FEATURES))
    actions = np.zeros(n_rows)
    policy_driven = kernel.policy_mask(rows if policy is not None else nobody, worlds, n_vehicles)
    dtype = next(policy.parameters(), torch.zeros((), dtype=torch.float32)).dtype if policy is not None else None
    has_attention = True
    steps = range(horizon)
    if progress:
        from tqdm import tqdm
        steps = tqdm(steps, desc=progress, unit='step', leave=False)
    for t in steps:
        kernel.begin_step(t, traffic, neighbours, road, scripts, decisions, controlled, commands, policy_driven)
        if policy is None:
            kernel.world_driven_attention(t, rows, decisions, out.attention)
            kernel.end_step(t, traffic, neighbours, road, scripts, decisions, controlled, commands, nobody, actions,
                            prev, out, safety)
            continue
        kernel.policy_inputs(traffic, neighbours, prev, rows, scale, channels, features)
        action, state = policy.act(state, torch.as_tensor(features, dtype=dtype),
                                   torch.as_tensor(channels, dtype=dtype))
        actions[:] = action.accel.double().numpy()
        if action.attention is None:
            has_attention = False
        else:
            out.attention[:, t] = action.attention.double().numpy()
        kernel.end_step(t, traffic, neighbours, road, scripts, decisions, controlled, commands, rows, actions, prev,
                        out, safety)
    return has_attention


def warm_up(sim_config: SimConfig | None = None, policy: DriverPolicy | None = None,
            scaler: Scaler | None = None) -> float:
    """
    Compile the kernels (or load them from numba's cache) by rolling out a tiny scene once.

    The scene is rolled out with every kind of policy path: a compiled NIDM, an untrained MLP
    through `act`, and the world's own drivers (the Bayesian filter's included); the predictor's
    history features are computed once. The kernels depend on the argument types only, so
    untrained models do. A given policy (with its scaler) is rolled out too, with its own settings,
    so that the first real scene meets no path of it that never ran before (NIDM's reweighted prior).

    :return: the seconds it took.
    """
    import time

    from nidm_ros.learning.registry import default_config, MODELS
    from nidm_ros.sim.episodes import spawn

    started = time.perf_counter()
    sim_config = sim_config or SimConfig()
    n = N_FEATURES
    unit = Scaler(feature_mean=[0.0] * n, feature_std=[1.0] * n, fill=[0.0] * n, accel_mean=0.0, accel_std=1.0,
                  displacement_mean=[0.0], displacement_std=[1.0])
    state, drivers = spawn(sim_config, 0, [0])
    driven = ~drivers.starts_on_ramp & drivers.exists
    driven[:, 0] = False
    history = np.zeros((int(driven.sum()), 30, n))
    channels = np.zeros(history.shape[:2] + (len(TRACK_CHANNELS),))  # for the filter, which reads them
    rows = channels.reshape(-1, len(TRACK_CHANNELS))
    kernel.standardized_features(rows, feature_scale(unit, sim_config), np.zeros((len(rows), n)))  # the histories'
    policies = [(MODELS[name][0](default_config(name, sim_config), unit).eval(), unit) for name in MODELS]
    if policy is not None:
        policies.append((policy, scaler or unit))
    for model, model_scaler in policies:
        for compiled in (True, False):
            joint_rollout(model, model_scaler, state, drivers, np.zeros(state.position.shape), driven, history, 2, 3,
                          sim_config, compiled=compiled, history_channels=channels)
    return time.perf_counter() - started
