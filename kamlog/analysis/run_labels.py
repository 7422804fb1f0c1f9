"""A run's configuration label: the paper's [b, p] row and the method options that differ from it."""

from __future__ import annotations

from typing import Any

from kamlog.method_options import differences, label_text

Z_ITERATIONS = {1000: 4000, 2000: 3000}
"""[0, z] iterations by the burn-in of the run that produced z (the paper's text): the row's own iterations."""


def configuration_label(
    sampler: str,
    burn_in: int,
    prior_kind: str,
    source_burn_in: int | None = None,
    config: dict[str, Any] | None = None,
) -> str:
    """The label of a run's configuration: the paper's row (``RW MCMC``, ``MCMC Kameleon [1000,np]``,
    ``[0,z from 1000]`` ...), then the method options of ``config`` that differ from the row's
    (:func:`row_differences`), e.g. ``MCMC Kameleon [1000,np] approach=none``."""
    if sampler == "rw":
        row = "RW MCMC" if prior_kind in ("rw", "np") else f"RW MCMC [{prior_kind}]"
    elif prior_kind == "z":
        row = f"MCMC Kameleon [{burn_in},z" + (f" from {source_burn_in}]" if source_burn_in is not None else "]")
    else:
        row = f"MCMC Kameleon [{burn_in},{prior_kind}]"
    found = row_differences(config, prior_kind, source_burn_in) if config is not None else {}
    return f"{row} {label_text(found)}" if found else row


def row_differences(config: dict[str, Any], prior_kind: str, source_burn_in: int | None = None) -> dict[str, Any]:
    """The method options of a run's ``config`` that its row label does not already say, and that differ
    from the row's: the sampler and a Kameleon run's burn-in are in the row; a row's iterations are
    5000, or those of its [0, z] row (:data:`Z_ITERATIONS`); an RW run's burn-in is 0; the rest are the
    options' defaults."""
    kameleon = config.get("sampler", "kameleon") == "kameleon"
    reference: dict[str, Any] = {} if kameleon else {"burn_in": 0}
    if prior_kind == "z" and source_burn_in in Z_ITERATIONS:
        reference["iterations"] = Z_ITERATIONS[source_burn_in]
    return differences(config, reference, skip=("sampler", "burn_in") if kameleon else ("sampler",))


def run_configuration(config: dict[str, Any], prior: dict[str, Any], object_name: str) -> str:
    """The :func:`configuration_label` of a run from its recorded ``/run/config`` config and prior."""
    sampler, burn_in = str(config.get("sampler")), int(config.get("burn_in") or 0)
    source_burn_in = as_int(prior.get("source_burn_in"))
    return configuration_label(sampler, burn_in, prior_kind(config, prior, object_name), source_burn_in, config)


def prior_kind(config: dict[str, Any], prior: dict[str, Any], object_name: str) -> str:
    """The paper's prior label (np, p, c, z; rw for an RW run from a random start) of a run."""
    kind = prior.get("kind", "random")
    if kind == "random":
        return "rw" if config.get("sampler") == "rw" else "np"
    if kind == "seed-subsample":
        return "z"
    return "c" if prior.get("source_object") not in (None, object_name) else "p"


def as_int(value: Any) -> int | None:
    try:
        return None if value is None else int(value)
    except (TypeError, ValueError):
        return None
