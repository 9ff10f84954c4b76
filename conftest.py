"""pytest (``make test``): the pinned floating-point environment of the report (jou_lib.fpenv), set
before numpy loads, so the notebook kernels nbval starts compute as ``make report`` did."""

from jou_lib.fpenv import apply_pinned_environment

apply_pinned_environment()
