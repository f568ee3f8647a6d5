"""Gradient-based tuning of jaxforce controllers (``jaxforce tune``), using jaxforce's public API only.

Modules: :mod:`.config` (TOML, checks), :mod:`.reparam` (constraints by construction),
:mod:`.objective` (batched scenario runs), :mod:`.estimators` (pathwise, smoothing, alpha-order,
zero-order, trimmed, windowed gradients), :mod:`.auto` (the default estimator's choice),
:mod:`.optimize` (guarded Adam, checkpoints, batched tuner),
:mod:`.batched` (:func:`tune_batched`: one gain set per membrane), :mod:`.baseline` (pycma CMA-ES /
random search), :mod:`.certify` (stability, held-out evaluation), :mod:`.gradcheck`, :mod:`.report`,
:mod:`.pipeline` (one run end to end), :mod:`.compare` (estimators vs pycma), :mod:`.bench`, :mod:`.cli`,
:mod:`.shipped` (the shipped configs and tuned sets, found from any working directory).
See ``docs/tuning.md``.
"""

from .batched import tune_batched
from .config import TuneConfig, from_dict as config_from_dict, load as load_config
from .reparam import Reparam, Spec

__all__ = ["Reparam", "Spec", "TuneConfig", "config_from_dict", "load_config", "tune_batched"]
