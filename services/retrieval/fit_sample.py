"""Which models the index build fits its descriptor on.

The fit (GALIF's vocabulary, the network's training) holds its models' descriptor inputs in memory,
about 9 MB a model with galif-cnn on polar-142; the encoding needs one model's at a time. So a
database larger than the fit's cap is fitted on a sample of it and every model is encoded.
"""

from __future__ import annotations


def fit_sample(models: int, fit_models: int | None) -> list[int]:
    """The listing positions of the models to fit on: every one when there are at most fit_models
    (None: no cap), else fit_models of them evenly spread (positions k * models // fit_models). The
    listing is by category, so the sample keeps the categories' proportions and holds every
    category of at least ceil(models / fit_models) models."""
    check_fit_models(fit_models)
    if fit_models is None or models <= fit_models:
        return list(range(models))
    return [k * models // fit_models for k in range(fit_models)]


def check_fit_models(fit_models: int | None) -> None:
    """Refuse a cap that is not a whole number >= 1 (None: no cap)."""
    if fit_models is not None and (isinstance(fit_models, bool) or not isinstance(fit_models, int) or fit_models < 1):
        raise ValueError(f"fit_models must be a whole number >= 1, got {fit_models!r}")
