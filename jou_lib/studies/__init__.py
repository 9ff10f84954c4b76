"""The analyses the notebooks run on top of the pipeline: the published tables and their refit
(:mod:`.published`), multivariate normality (:mod:`.normality`), the stated rules' power
(:mod:`.rule_checks`), model validation and consistency (:mod:`.validation`), held-out trials on real
robots (:mod:`.heldout`), inference with the trial as the independent unit and a family of tests
(:mod:`.clustered`), what holds by construction and how much it moves (:mod:`.sensitivity`), raw vs
fused odometry (:mod:`.odometry_checks`) and the annotated covariance's NEES (:mod:`.annotate_study`).
Imported only by notebooks, plotting and the CLI.
"""
