"""
`idm_filter`: the Bayes limit of the ramp-merge world, a particle filter over each driver's parameters.

A learned model must infer from 3 s of history how a driver drives. In this world the answer is
known in principle: the world's prior over driver parameters (ψ ~ U(low, high), each parameter's
ψ̃ ~ Beta(φψ, φ(1−ψ)), `nidm_ros.sim.drivers`) and the world's own driver (IDM, C-IDM attention
with its sticky yield state, the braking limit and the stop rule, `nidm_ros.sim`) give the
posterior over a driver's parameters given the accelerations it was seen to apply. This filter
samples that posterior and lets the world's drivers drive the sampled parameters forward
(`world_parameters`, `world_yielding`), exactly as the simulator anchor drives the true ones. It is
the accuracy limit of a world whose generative model is known, not a predictor for traffic whose
model is unknown: the learned models are measured against it.

Likelihood: the accelerations a_t of the history (the one applied at row t is row t + 1's
`ego_prev_accel`) are the world's applied accelerations plus Gaussian noise of standard
deviation σ (`accel_noise`). The world's are computed for every particle by calling the world's
scalar functions (`idm_scalar`, `yields_scalar`, `applied_acceleration`), the yield flag carried
from step to step as the world carries it (a driver that yielded to a merger keeps yielding to
it). Whether the driver was already yielding before the first row is unknown: both cases are
followed, each with prior probability 1/2, until they agree. A history on the ramp (the car has
not started to move over) is scored by the world's ramp driver instead: IDM towards its
ramp-lane leader and the ramp's end, the lower demand; so the predictor can draw an on-ramp car's
driver from its posterior (`PredictorConfig.merger_driver`). Parameters the history cannot
inform (a_th always: MOBIL decides for ramp vehicles only; politeness and b_safe where no merger
was merging) are integrated out and drawn from their prior given ψ at the end.

Sampler (per driver, compiled): P particles drawn from the prior with the world's own sampler
(`sample_driver_parameters`), then adaptive tempering (Del Moral et al. 2006): the likelihood is
raised to β rising from 0 to 1 in steps chosen so that the effective sample size of each
reweighting is `ess_fraction`·P; after each reweighting the particles are resampled and moved by
random-walk Metropolis–Hastings in ψ̃-space (ψ's position in its range and every ψ̃, through a
logit), with the proposal covariance of the particles themselves. So the ESS does not collapse as σ shrinks: a smaller σ
costs more stages instead. A proposal is rejected as soon as its partial log-likelihood falls
below what acceptance needs (exact: every term is ≤ 0), so most rejections cost a few steps.
K samples are then taken from distinct ancestors and moved `final_moves` times more.

Warm start (`warm_start`): the predictor filters every driver at every step, and its next history
is this one shifted by a row. The posterior of the previous history is then carried over: its
particles reweighted by L(new history)/L(previous history) (an exact importance step between the
two posteriors), resampled and moved; where that reweighting's ESS is below `ess_fraction`·P the
driver is filtered afresh from the prior.

Shapes: B drivers, H history rows, P particles, K samples per driver, N = B·K rollout rows.

Reading order: `observations` (a history as rows), `likelihood` (the prior in ψ̃-space and the
likelihood, compiled), `sampler` (the tempered SMC, compiled), `policy` (IDMFilterConfig and
IDMFilter, the DriverPolicy the registry, the predictor and the evaluation load).
"""

from nidm_ros.learning.idm_filter.likelihood import log_likelihoods, prior_and_parameters
from nidm_ros.learning.idm_filter.observations import Observations, observations
from nidm_ros.learning.idm_filter.policy import FilterState, IDMFilter, IDMFilterConfig, Posterior
from nidm_ros.learning.idm_filter.sampler import DIAGNOSTICS, parameters_of

__all__ = ['DIAGNOSTICS', 'IDMFilter', 'IDMFilterConfig', 'FilterState', 'Observations', 'Posterior',
           'log_likelihoods', 'observations', 'parameters_of', 'prior_and_parameters']
