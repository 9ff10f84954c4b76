"""Figures for the report. Only this package imports matplotlib's pyplot (lazily).

:mod:`.core` holds the style and :func:`save_figure`; each other module holds the plots of one
part of the report (:mod:`.sensors`: notebook 01; :mod:`.vive`: notebook 02; :mod:`.model`:
notebook 04; :mod:`.uncertainty`: notebook 03; :mod:`.rules`: notebook 03's checks of the stated
rules; :mod:`.validation`: notebook 05).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_namespace

if TYPE_CHECKING:  # for type checkers and editors; at run time each name is imported when first used
    from .core import SIDE_COLOURS, STYLE, save_figure, style, use_style
    from .model import COMPONENT_LABELS, plot_component_fit, plot_model_components, plot_per_metre_model
    from .sensors import (
        SOURCE_STYLE, moving_average, plot_gnss_headings, plot_gnss_paths, plot_paths, plot_sensor_paths,
        plot_sensor_timeseries
    )
    from .vive import plot_error_vs_distance, plot_vive_error_field, plot_vive_triplets
    from .uncertainty import (
        ERROR_LABELS, IMU_COLOURS, plot_error_pair, plot_error_pairs_grid, plot_errors_vs_loop,
        plot_errors_vs_loop_grid, plot_final_poses, plot_final_poses_grid, plot_imu_signature,
        plot_leg_paths, plot_leg_paths_grid, plot_mahalanobis_qq, plot_normality_p_values, plot_sampling_z,
        plot_theta_time
    )
    from .rules import plot_false_alarms, plot_outlier_power
    from .validation import (
        METHOD_STYLE, plot_anees, plot_apply_covariance, plot_coefficient_intervals, plot_distance_scaling,
        plot_interval_coverage, plot_lever_arm_fit, plot_lovo_errors, plot_min_eigenvalue
    )

_EXPORTS = {
    "SIDE_COLOURS": ".core",
    "STYLE": ".core",
    "save_figure": ".core",
    "style": ".core",
    "use_style": ".core",
    "COMPONENT_LABELS": ".model",
    "plot_component_fit": ".model",
    "plot_model_components": ".model",
    "plot_per_metre_model": ".model",
    "SOURCE_STYLE": ".sensors",
    "moving_average": ".sensors",
    "plot_gnss_headings": ".sensors",
    "plot_gnss_paths": ".sensors",
    "plot_paths": ".sensors",
    "plot_sensor_paths": ".sensors",
    "plot_sensor_timeseries": ".sensors",
    "plot_error_vs_distance": ".vive",
    "plot_vive_error_field": ".vive",
    "plot_vive_triplets": ".vive",
    "ERROR_LABELS": ".uncertainty",
    "IMU_COLOURS": ".uncertainty",
    "plot_error_pair": ".uncertainty",
    "plot_error_pairs_grid": ".uncertainty",
    "plot_errors_vs_loop": ".uncertainty",
    "plot_errors_vs_loop_grid": ".uncertainty",
    "plot_final_poses": ".uncertainty",
    "plot_final_poses_grid": ".uncertainty",
    "plot_imu_signature": ".uncertainty",
    "plot_leg_paths": ".uncertainty",
    "plot_leg_paths_grid": ".uncertainty",
    "plot_mahalanobis_qq": ".uncertainty",
    "plot_normality_p_values": ".uncertainty",
    "plot_sampling_z": ".uncertainty",
    "plot_theta_time": ".uncertainty",
    "plot_false_alarms": ".rules",
    "plot_outlier_power": ".rules",
    "METHOD_STYLE": ".validation",
    "plot_anees": ".validation",
    "plot_apply_covariance": ".validation",
    "plot_coefficient_intervals": ".validation",
    "plot_distance_scaling": ".validation",
    "plot_interval_coverage": ".validation",
    "plot_lever_arm_fit": ".validation",
    "plot_lovo_errors": ".validation",
    "plot_min_eigenvalue": ".validation",
}
__getattr__, __dir__ = lazy_namespace(__name__, _EXPORTS)


__all__ = [
    "STYLE", "SIDE_COLOURS", "style", "use_style", "save_figure",
    "COMPONENT_LABELS", "plot_component_fit", "plot_model_components", "plot_per_metre_model",
    "SOURCE_STYLE", "moving_average", "plot_paths", "plot_sensor_paths", "plot_sensor_timeseries",
    "plot_gnss_paths", "plot_gnss_headings",
    "plot_vive_error_field", "plot_error_vs_distance", "plot_vive_triplets",
    "ERROR_LABELS", "IMU_COLOURS", "plot_errors_vs_loop", "plot_errors_vs_loop_grid",
    "plot_leg_paths", "plot_leg_paths_grid", "plot_theta_time", "plot_imu_signature", "plot_final_poses",
    "plot_final_poses_grid", "plot_error_pair", "plot_error_pairs_grid", "plot_mahalanobis_qq",
    "plot_normality_p_values", "plot_sampling_z", "plot_outlier_power", "plot_false_alarms",
    "METHOD_STYLE", "plot_coefficient_intervals", "plot_interval_coverage", "plot_lever_arm_fit", "plot_lovo_errors",
    "plot_min_eigenvalue", "plot_distance_scaling", "plot_anees", "plot_apply_covariance",
]  # fmt: skip
