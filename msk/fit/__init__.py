"""Learning muscle lengths l(q) and the muscle Jacobian L(q) from sampling sessions (thesis Section 4.3).

    from msk.fit import load_muscle_model
    mm = load_muscle_model(DIR)       # numpy only
    mm.lengths(alpha); mm.jacobian(alpha); mm.in_domain(alpha)

Fitting (needs torch): :func:`msk.fit.fitting.fit_muscle_model`; the artifact: :mod:`msk.fit.artifact`.
"""

from msk.fit.model import MuscleModel, OutOfDomainWarning
from msk.fit.model_file import load_muscle_model

__all__ = ["MuscleModel", "OutOfDomainWarning", "load_muscle_model"]
