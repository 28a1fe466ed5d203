"""Run the paper's monoped leap with every pointwise backend and print what each achieved.

Run it from any folder: ``python examples/leap_backends.py`` (after
``python -m pip install -e '.[all]'``).
"""

from __future__ import annotations

import pandas as pd

import study


def main() -> pd.DataFrame:
    """One leap per backend; the summary rows side by side."""
    rows = [
        study.run("monoped_leap", backend, variant="improved").summary
        for backend in ("decoupled", "feedback_linearizing", "traction_qp")
    ]
    table = pd.concat(rows, ignore_index=True)
    columns = ["backend", "solver", "success", "liftoff_velocity_error", "pitch_error_at_liftoff"]
    print(table[columns].to_string(index=False))
    return table


if __name__ == "__main__":
    main()
