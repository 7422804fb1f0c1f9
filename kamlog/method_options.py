"""The method options of a run: what tells two configurations apart in labels, groups and file names.

A method option is an option of the options table (:data:`kamlog.config.OPTIONS`) not declared
``method=False`` (target, object, prior and seed are not), so a new option is one. It applies to a run
when its scope does (:func:`applies`); one that does not apply tells no runs apart. :func:`method_values`
reads a recorded ``/run/config`` (a missing key reads as the default), :func:`differences` names the
options that differ from a reference, :func:`label_text` writes them for a label (``approach=none``) and
:func:`name_text` for a file name (``approach-none``, or a stable hash ``opts-1a2b3c4d`` when many).
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable, Mapping
from typing import Any

from kamlog.config import OPTIONS
from kamlog.options import Option

METHOD_OPTIONS: tuple[Option, ...] = tuple(o for o in OPTIONS if o.method)
"""The method options, in the options table's order."""
NAME_DIFFERENCES = 3
"""At most this many differences are spelt out in a file name (more: a hash of them)."""
NAME_LENGTH = 40
"""The longest spelt-out differences in a file name (longer: a hash of them)."""

ROW_OPTIONS = ("sampler", "burn_in", "iterations")
"""The method options that a label's paper row shows (``MCMC Kameleon [1000,np]``) and that ``kamlog reproduce``
sets for each row itself."""
RANDOM_HISTORY = ("initial_history_size", "np_history")
"""Options that shape the random initial history only: a run with a prior (a recording or seed file) starts
from the prior's states instead, and an RW run draws just its start state from it."""

_DEFAULTS = {o.name: o.default for o in OPTIONS}
BEFORE_THE_OPTION = {"median_states": "all"}
"""What a run recorded before an option existed did, where that is not the option's default: such runs are
labelled and grouped by what they did."""


def applies(option: Option, config: Mapping[str, Any]) -> bool:
    """Whether ``option`` has an effect on the run of ``config``: its scope (any, Kameleon or grasp runs), and
    for the options of the random initial history (:data:`RANDOM_HISTORY`) a Kameleon run without a prior."""
    if option.name in RANDOM_HISTORY and (
        config.get("sampler", _DEFAULTS["sampler"]) != "kameleon" or config.get("prior", "random") != "random"
    ):
        return False
    if option.scope == "kameleon":
        return config.get("sampler", _DEFAULTS["sampler"]) == "kameleon"
    if option.scope == "grasp":
        return config.get("target", _DEFAULTS["target"]) == "grasp"
    return True


def canonical(option: Option, value: Any) -> Any:
    """``value`` as the option's kind (a recorded ``1`` of a float option is ``1.0``); None stays None, and
    a value that is not of the kind at all stays as it is."""
    if value is None or isinstance(value, bool) != (option.kind is bool):
        return value
    try:
        return option.kind(value)
    except (TypeError, ValueError):
        return value


def method_values(config: Mapping[str, Any]) -> dict[str, Any]:
    """Every method option's value in a recorded ``/run/config``: where the config lacks it, what runs did
    before the option existed (:data:`BEFORE_THE_OPTION`, else its default); None where it does not apply."""
    return {
        o.name: canonical(o, config.get(o.name, BEFORE_THE_OPTION.get(o.name, o.default)))
        if applies(o, config)
        else None
        for o in METHOD_OPTIONS
    }


def differences(
    config: Mapping[str, Any], reference: Mapping[str, Any] | None = None, *, skip: Iterable[str] = ()
) -> dict[str, Any]:
    """The applicable method options of ``config`` whose value is not the reference's, in table order.

    Args:
        config: a run's configuration (a recorded ``/run/config``, or ``RunConfig.to_dict()``).
        reference: values that are not differences (default: the options' defaults), e.g. the iterations
            of a paper row.
        skip: options that never count as differences (those a label or name shows otherwise).
    """
    reference = reference or {}
    skipped = set(skip)
    values = method_values(config)
    return {
        o.name: values[o.name]
        for o in METHOD_OPTIONS
        if o.name not in skipped
        and applies(o, config)
        and values[o.name] != canonical(o, reference.get(o.name, o.default))
    }


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "none"
    return repr(value) if isinstance(value, float) else str(value)


def label_text(found: Mapping[str, Any]) -> str:
    """Differences as a label writes them: ``approach=none mu=0.5`` (empty when there are none)."""
    return " ".join(f"{name}={_text(value)}" for name, value in found.items())


def row_label(label: str) -> str:
    """A configuration label without the method options it names (``MCMC Kameleon [1000,np] approach=none``
    is ``MCMC Kameleon [1000,np]``): the paper's row that the configuration is a variant of."""
    words = label.split(" ")
    while words and "=" in words[-1]:
        words.pop()
    return " ".join(words)


def name_text(found: Mapping[str, Any]) -> str:
    """Differences as a file name writes them: ``approach-none``, ``approach-none_mu-0.5``; more than
    :data:`NAME_DIFFERENCES` of them, or longer than :data:`NAME_LENGTH` characters, are ``opts-`` and 8 hex
    digits of the SHA-256 of them (stable: it depends on the differing options' names and values only).
    Empty when there are none."""
    if not found:
        return ""
    words = (
        f"{name.replace('_', '-')}-{re.sub(r'[^0-9A-Za-z.+]', '-', _text(value))}" for name, value in found.items()
    )
    text = "_".join(words)
    if len(found) <= NAME_DIFFERENCES and len(text) <= NAME_LENGTH:
        return text
    canonical_json = json.dumps(dict(found), sort_keys=True, separators=(",", ":"))
    return "opts-" + hashlib.sha256(canonical_json.encode()).hexdigest()[:8]


def protocol_text(config: Mapping[str, Any]) -> str:
    """The method options of ``config`` other than :data:`ROW_OPTIONS` that differ from their defaults, as a
    label writes them: what a ``kamlog reproduce --config`` file changed for every run (empty for Table I's).
    ``config`` may be a stats-table row, whose nulls (options that do not apply) count as unset."""
    present = {key: value for key, value in config.items() if value is not None}
    return label_text(differences(present, skip=ROW_OPTIONS))
