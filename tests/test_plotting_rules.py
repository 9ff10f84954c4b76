"""The figures of the rule checks (jou_lib.plotting.rules): what they draw, from a small study."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from jou_lib import plotting  # noqa: E402
from jou_lib.studies.rule_checks import outlier_power_study, single_test_power  # noqa: E402

S = np.diag([1e-5, 3e-5, 2e-5])


def test_power_and_false_alarm_figures():
    study = outlier_power_study([(10, S), (10, S), (30, S)], ks=(0.0, 3.0, 6.0), n_rep=200, seed=1)
    closed = pd.DataFrame([{"n": n, "k": k, "power": single_test_power(n, k)} for n in (10, 30) for k in np.linspace(0, 8, 9)])
    ax = plotting.plot_outlier_power(study, closed)
    assert len(ax.lines) >= 2  # one closed-form curve per size (plus the error-bar lines)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["n = 10", "n = 30"]
    assert "Mahalanobis" in ax.get_xlabel() and ax.get_ylim()[1] > 1
    ax2 = plotting.plot_false_alarms(study, alpha=0.01)
    labels = [t.get_text() for t in ax2.get_legend().get_texts()]
    assert sorted(labels) == sorted(["α = 0.01", "no outlier", "outlier at 3", "outlier at 6"])
    assert ax2.get_xlabel().startswith("legs in the group")
    plt.close("all")
