"""``python -m study``: see :mod:`study.cli`.

One BLAS thread, set before numpy is imported (OpenBLAS reads it when it loads): at these
problem sizes a second thread only adds tail latency, and timings must be comparable.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import sys  # noqa: E402

from study.cli import main  # noqa: E402

sys.exit(main())
