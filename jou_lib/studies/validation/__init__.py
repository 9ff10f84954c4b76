"""How good is the model? Intervals for its coefficients, prediction of held-out velocities, a valid
covariance everywhere, and the consistency (NEES) of the accumulated covariance on held-out legs.

* **Coefficient intervals** (:func:`coefficient_intervals`, :func:`bootstrap_intervals`): the
  quadratic fit ``X = A⁺B`` (4.58) is linear in the group statistics, so its covariance follows
  from theirs. ``'sampling'``: the sampling variances of the statistics of Gaussian legs — a mean
  component Σ_ii/n, a covariance entry (Σ_ij² + Σ_ii Σ_jj)/(n − 1) (Wishart) — propagated exactly,
  ``Cov X = A⁺ V A⁺ᵀ``, normal quantiles; it needs only the published statistics. ``'ols'``: the
  textbook least-squares interval from the residuals, ``s² (AᵀA)⁻¹`` with t(N − 3): it also
  covers a misfit of the quadratic, but with N = 4 groups it rests on one degree of freedom.
  ``'bootstrap'``: legs resampled with replacement within each group (percentile intervals); needs
  the legs. ``'parametric'``: Gaussian legs drawn from the published statistics (no legs needed;
  the same assumptions as 'sampling').
* **Coverage** (:func:`coverage_study`, :func:`physical_coverage`): how often the intervals contain a
  known truth over simulated experiments, for the coefficients or for the fitted values at the
  design's vθ (:func:`fitted_value_intervals` — the target a truth that is not a parabola gives), on
  the simulator's five trajectories or a given design (e.g. the thesis's published groups); the rate's
  interval clusters by replicate (:func:`clustered_rate`), whose intervals share its legs.
* **Leave-one-velocity-out** (:func:`lovo_cv`): each trajectory (a forward vθ and its backward leg)
  is held out, both models are fitted to the others and predict its mean and covariance;
  :func:`lovo_breakdown` separates interpolation (inner vθ) from extrapolation (the ends) and can
  leave single groups out of the evaluation.
* **Positive semi-definiteness** (:func:`psd_check`, :func:`fit_cholesky_model`): the six
  covariance entries of the quadratic model are fitted independently; a fit of a Cholesky factor
  ``Σ(vθ) = L(vθ) L(vθ)ᵀ`` with L quadratic in vθ is PSD everywhere.
* **Consistency** (:func:`nees`, :func:`anees_bounds`, :func:`accumulate_tracks`): the normalised
  estimation error squared ``rᵀ Σ⁻¹ r`` of held-out legs, averaged, against its χ² bounds; and the
  fraction of legs inside the 95 % region. :func:`fair_consistency` fits both models to simulated
  legs of a physical truth (:func:`simulate_tracks`) or a quadratic one along the leg
  (:func:`quadratic_tracks`) and judges them on held-out legs, so that each model can be judged on a
  truth it was not built from. :func:`psd_at_points` checks Σ at the measured vθ themselves.

Pure math except :func:`extract_tracks`, which reads bags through :mod:`jou_lib.io.bags`.

Modules: :mod:`.intervals` (coefficient and fitted-value intervals), :mod:`.rates` (a rate's
interval, clustered by replicate), :mod:`.coverage` (coverage over simulated experiments),
:mod:`.lovo` (leave-one-velocity-out), :mod:`.lever_arm` (the mean residuals and the lever-arm
evidence), :mod:`.psd` (the PSD checks and the Cholesky fit), :mod:`.tracks` (leg tracks with
checkpoints, from bags or simulated) and :mod:`.anees` (NEES consistency). Each name is imported
from its module when first used (:mod:`jou_lib.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_namespace

if TYPE_CHECKING:  # for type checkers and editors; at run time each name is imported when first used
    from .intervals import (
        TERMS, METHODS, sampling_variances, coefficient_intervals, bootstrap_intervals,
        parametric_bootstrap_intervals, fitted_value_intervals
    )
    from .coverage import model_groups, draw_groups, true_coefficients, coverage_study, physical_coverage
    from .rates import clustered_rate
    from .lovo import kl_divergence, lovo_cv, lovo_summary, lovo_regions, lovo_breakdown
    from .lever_arm import mean_residuals, lever_arm_table, lever_arm_evidence, lever_arm_robustness
    from .psd import psd_check, psd_at_points, CholeskySideFit, CholeskyModel, fit_cholesky_model
    from .anees import nees, anees_bounds, consistency, fair_consistency, accumulate_tracks, consistency_table
    from .tracks import (
        extract_tracks, physics_dataset, simulate_tracks, quadratic_tracks, tracks_legs, checkpoint_groups
    )

_EXPORTS = {
    "TERMS": ".intervals",
    "METHODS": ".intervals",
    "sampling_variances": ".intervals",
    "coefficient_intervals": ".intervals",
    "bootstrap_intervals": ".intervals",
    "parametric_bootstrap_intervals": ".intervals",
    "fitted_value_intervals": ".intervals",
    "model_groups": ".coverage",
    "draw_groups": ".coverage",
    "true_coefficients": ".coverage",
    "coverage_study": ".coverage",
    "physical_coverage": ".coverage",
    "clustered_rate": ".rates",
    "_wilson": ".rates",  # not public; importable from here as before the split
    "kl_divergence": ".lovo",
    "lovo_cv": ".lovo",
    "lovo_summary": ".lovo",
    "lovo_regions": ".lovo",
    "lovo_breakdown": ".lovo",
    "mean_residuals": ".lever_arm",
    "lever_arm_table": ".lever_arm",
    "lever_arm_evidence": ".lever_arm",
    "lever_arm_robustness": ".lever_arm",
    "psd_check": ".psd",
    "psd_at_points": ".psd",
    "CholeskySideFit": ".psd",
    "CholeskyModel": ".psd",
    "fit_cholesky_model": ".psd",
    "nees": ".anees",
    "anees_bounds": ".anees",
    "consistency": ".anees",
    "fair_consistency": ".anees",
    "accumulate_tracks": ".anees",
    "consistency_table": ".anees",
    "extract_tracks": ".tracks",
    "physics_dataset": ".tracks",
    "simulate_tracks": ".tracks",
    "quadratic_tracks": ".tracks",
    "tracks_legs": ".tracks",
    "checkpoint_groups": ".tracks",
}
__getattr__, __dir__ = lazy_namespace(__name__, _EXPORTS)

__all__ = [
    "TERMS",
    "METHODS",
    "sampling_variances",
    "coefficient_intervals",
    "bootstrap_intervals",
    "parametric_bootstrap_intervals",
    "model_groups",
    "draw_groups",
    "true_coefficients",
    "clustered_rate",
    "fitted_value_intervals",
    "coverage_study",
    "physical_coverage",
    "kl_divergence",
    "lovo_cv",
    "lovo_summary",
    "lovo_regions",
    "lovo_breakdown",
    "mean_residuals",
    "lever_arm_table",
    "lever_arm_evidence",
    "lever_arm_robustness",
    "psd_check",
    "psd_at_points",
    "CholeskySideFit",
    "CholeskyModel",
    "fit_cholesky_model",
    "nees",
    "anees_bounds",
    "consistency",
    "extract_tracks",
    "physics_dataset",
    "simulate_tracks",
    "quadratic_tracks",
    "fair_consistency",
    "tracks_legs",
    "checkpoint_groups",
    "accumulate_tracks",
    "consistency_table",
]
