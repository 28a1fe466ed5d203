"""Layer 0, below ``plants``: what every layer shares and nothing physical.

* :mod:`common.errors`: the exception hierarchy rooted at ``StudyError`` and the range checks.
* :mod:`common.suggest`: the one "did you mean" helper.
* :mod:`common.toml`: the one TOML reader (clear one-line errors) and writer (escaped).
* :mod:`common.reasons`: failure reasons split into clauses and grouped by cause.

It imports nothing of the project.
"""
