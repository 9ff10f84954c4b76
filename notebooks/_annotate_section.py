# Cells for notebook 05 (after section 7) or a notebook 06: the effect of `jou annotate` and
# `jou rosparam --for`. Cells are separated by `# %%` markers (jupytext "percent" format). In notebook 05
# drop the two cells marked "standalone": the names they define (SIM_DIR, SEED, FIGURES, truth, test,
# sim_phys, V, plotting, np, pd, Path, display, Markdown) are notebook 05's. As a script (`python
# notebooks/_annotate_section.py` from notebooks/) it runs top to bottom.

# %% [markdown]
# ## 8 · The model where ROS users need it: `jou annotate` and `jou rosparam --for`
#
# `jou annotate MODEL.yaml BAG --out OUT` (`jou_lib.annotate.annotate_bag`) writes a copy of a bag in
# which the odometry under test carries the model's uncertainty in its standard fields, every other
# message byte for byte: `pose.covariance` is the §7 accumulation since the last update (eqs. 7.1–7.3,
# reset every `--update-distance`, here at the start of each leg), rotated into the header frame;
# `twist.covariance` is the per-metre noise Q at the message's velocity, per second: `Q |v| / Δt`, the
# covariance of the velocity averaged over the message period Δt, so that a filter integrating the
# twist message by message adds `Δt² Q |v| / Δt = Q Δd` — the model's own growth per metre
# (`jou_lib.ros_covariance`). `jou rosparam --for diff_drive_controller` instead writes the two constant
# diagonals that controller puts into every message, at a nominal velocity (here 0.5 m/s straight; the
# pose diagonal over the 15 cm update distance).
#
# What does a localisation node gain? On the held-out legs of section 4 (physics mode, seed in the
# parameters cell), each leg start playing an update, the odometry's error against the Leica at 1, 2
# and 3 m, `r = p(A⁻¹ T_O)` in base_link (A the base's true motion, from the triplet frame through the
# setup's reflector layout), is compared with the covariance each source hands the node: **the bag's
# original** (the simulator writes zeros; robot_localization reads a zero variance as 1e-6), **the
# diff_drive_controller diagonal**, and **the annotated, velocity-dependent covariance** — the pose field
# directly, the twist field integrated over the leg (`jou_lib.annotate_study`). Two residuals: *as
# annotated* (the messages' pose, which `jou annotate` does not correct: it keeps the odometry's
# systematic error) and *mean removed* (the pose corrected by the model's mean, what `jou apply`
# writes: the covariance's own claim).

# %% standalone (notebook 06 only): parameters
SIM_DIR = "../build/sim05"  # the physics-mode simulation of notebook 05 (made once, reused)
SEED = 5
LOOPS = 30
TRAIN_LOOPS = 20
FIGURES = "../figures"

# %% standalone (notebook 06 only): the held-out legs and the physical fit of notebook 05, sections 4–5
from pathlib import Path

import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from jou_lib import plotting
from jou_lib import validation as V
from jou_lib.groups import group_statistics
from jou_lib.physics import PhysicsParams, fit_physical_model

plotting.use_style()
truth = PhysicsParams()
baglists = V.physics_dataset(SIM_DIR, truth, seed=SEED, loops=LOOPS)
tracks = V.extract_tracks(baglists)
train = [t for t in tracks if t.loop <= TRAIN_LOOPS]
test = [t for t in tracks if t.loop > TRAIN_LOOPS]
sim_groups, _ = group_statistics(V.tracks_legs(train), outlier_alpha=None)
sim_phys = fit_physical_model(sim_groups, readout=True, cov_groups=V.checkpoint_groups(train))

# %%
import matplotlib.pyplot as plt

from jou_lib.annotate import annotate_bag
from jou_lib.annotate_study import anees_pivot, annotation_consistency
from jou_lib.bags.rewrite import read_covariances
from jou_lib.formats.rosparam_nodes import diff_drive_diagonals, node_parameter_file, node_params_text
from jou_lib.plotting.annotate import plot_source_anees
from jou_lib.setup import default_setup

setup = default_setup()
odom = setup.topics.odom_filtered
bag = sorted(Path(SIM_DIR).glob("vtheta_+0.2_*.bag"))[0]
annotated = annotate_bag(sim_phys, bag, Path(SIM_DIR) / "annotated" / bag.name)
original = read_covariances(bag, odom)
written = read_covariances(annotated.out, odom)
a = annotated.annotation
print(f"{bag.name}: {annotated.n_edited} of {len(a.valid)} {odom} messages annotated, {annotated.n_messages} messages copied "
      f"({annotated.storage}); original covariances all zero: {not original['pose'].any() and not original['twist'].any()}")
print(f"message period {a.period_s * 1e3:.1f} ms; sigma of vx, vy, vyaw while driving: "
      + ", ".join(f"{np.sqrt(np.median(written['twist'][a.valid, k])) * 1e3:.2f}" for k in (0, 7, 35)) + " mm/s, mm/s, mrad/s")
diagonals = diff_drive_diagonals(sim_phys, vx=0.5, vtheta=0.0, distance=0.15, rate=1 / a.period_s)
doc, _ = node_parameter_file("diff_drive_controller", sim_phys, ros=2, distance=0.15, rate=1 / a.period_s)
print(node_params_text(doc, ["jou rosparam --for diff_drive_controller --ros 2 (the physical fit):"]))

# %%
study = annotation_consistency(test, sim_phys, setup.reference.lever, diagonals, a.period_s, scaling="linear")
tables = {res: anees_pivot(study, res).join(anees_pivot(study, res, "coverage")) for res in ("as annotated", "mean removed")}
pd.concat(tables, names=["residual"])

# %%
fig, axes = plt.subplots(1, 2, figsize=(7.2, 3.0), sharey=True)
for ax, res in zip(axes, ("as annotated", "mean removed")):
    plot_source_anees(study, res, ax=ax)
    ax.set_title(f"residual {res}", fontsize=8)
axes[1].set_ylabel("")
fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=3, frameon=False, fontsize=6.5)
fig.suptitle(f"NEES of {len(test)} held-out legs with each source's covariance — simulated (physics mode, seed {SEED})", fontsize=8.5)
plotting.save_figure(fig, "05_annotate_nees", FIGURES);

# %%
rows = study.set_index(["source", "field", "residual", "checkpoint"]).sort_index()


def at(src, field, res, col="anees"):
    return ", ".join(f"{v:.3g}" for v in rows.loc[(src, field, res)][col])


b = rows.loc[("annotated", "pose", "mean removed")]
display(Markdown(
    f"**About the model's mean the annotated covariance is consistent**: average NEES at 1, 2, 3 m "
    f"{at('annotated', 'pose', 'mean removed')} for the pose field (linear scaling, §7) and "
    f"{at('annotated', 'twist', 'mean removed')} for the twist integrated over the leg (bounds "
    f"[{b['anees_lo'].iloc[0]:.2f}, {b['anees_hi'].iloc[0]:.2f}]); the twist's per-component NEES "
    f"{at('annotated', 'twist', 'mean removed', 'nees_y')} (lateral) — the per-second conversion reproduces the "
    f"per-metre model. **The constant diagonals cannot**: diff_drive_controller's pose diagonal, right for the "
    f"0.15 m it was computed for, is {at('diff_drive_controller', 'pose', 'mean removed')} at 1–3 m (it does not "
    f"grow); its twist diagonal integrated is {at('diff_drive_controller', 'twist', 'mean removed')} — too large, "
    f"because it accrues per second while the robot accelerates, brakes and waits at the leg ends; here the "
    f"simulated robot's per-metre noise has no velocity dependence and no correlations, which a quadratic "
    f"model's has and a diagonal drops. The bag's zeros (read as 1e-6) give "
    f"{at('original', 'pose', 'mean removed')}. **As annotated** — the messages' own pose, which keeps the "
    f"odometry's systematic error (1.5 % scale, −2 mrad/m drift) — every covariance of the spread alone is "
    f"overconfident by orders of magnitude (annotated pose {at('annotated', 'pose', 'as annotated')}); "
    f"`--include-mean` (Σ + ē ēᵀ) gives {at('annotated', 'pose + mean', 'as annotated')} with "
    f"{at('annotated', 'pose + mean', 'as annotated', 'coverage')} of the legs inside their 95 % region. A node "
    f"fusing the twist cannot be given a systematic error as a covariance: calibrate it out, or correct the pose "
    f"(`jou apply`)."
))

# %%
# NBVAL_CHECK_OUTPUT
print(f"8. jou annotate on {bag.name}: {annotated.n_edited} of {len(a.valid)} odometry messages annotated; "
      f"held-out legs: {len(test)}")
for res in ("mean removed", "as annotated"):
    print(f"   average NEES at 1, 2, 3 m, residual {res}:")
    for (src, field), r in anees_pivot(study, res).iterrows():
        print(f"   {src:>21s} {field:<11s} " + " ".join(f"{v:9.3g}" for v in r.to_numpy()))
