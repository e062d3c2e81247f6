"""ACAS Xu for the aircraft case study: networks, file formats, advisories, our own networks.

- :mod:`.network`: :class:`Network` (a ReLU MLP with its input normalisation),
  ``.nnet`` read/write, ONNX read.
- :mod:`.advisory`: the five-network advisory logic (:class:`NetworkSet`,
  :func:`load_networks`), F-16 states to ACAS Xu inputs (:func:`encounter_inputs`),
  the range cut-off and the multi-aircraft logic (:func:`fleet_advisories`).
- :mod:`.mdp`, :mod:`.train`, :mod:`.build`: the reproducible pipeline that makes the
  shipped networks (a HorizontalCAS-style MDP solved by value iteration, compressed
  with torch); :mod:`.report`: agreement figures and policy plots; :mod:`.cli`: the
  ``build`` and ``report`` subcommands.

``load_networks()`` with no argument gives the project's own networks (package data).
torch, onnx and matplotlib are imported only by the functions that need them.
"""

from bbverify.aircraft.acasxu.advisory import (
    ADVISORIES,
    BANK_ANGLES_DEG,
    COC,
    RANGE_CUTOFF_FT,
    REAL_NETWORK_NAMES,
    SL,
    SR,
    TURN_RATES_DEG,
    WL,
    WR,
    FleetAdvice,
    NetworkSet,
    encounter_inputs,
    fleet_advisories,
    load_networks,
    pair_advisories,
    shipped_network_dir,
)
from bbverify.aircraft.acasxu.network import (
    ACASXU_INPUT_MAX,
    ACASXU_INPUT_MEAN,
    ACASXU_INPUT_MIN,
    ACASXU_INPUT_RANGE,
    MissingNetworkFile,
    Network,
    NetworkFileError,
    UnsupportedNetworkGraph,
    load_nnet,
    load_onnx,
    save_nnet,
)

__all__ = [
    "ACASXU_INPUT_MAX",
    "ACASXU_INPUT_MEAN",
    "ACASXU_INPUT_MIN",
    "ACASXU_INPUT_RANGE",
    "ADVISORIES",
    "BANK_ANGLES_DEG",
    "COC",
    "RANGE_CUTOFF_FT",
    "REAL_NETWORK_NAMES",
    "SL",
    "SR",
    "TURN_RATES_DEG",
    "WL",
    "WR",
    "FleetAdvice",
    "MissingNetworkFile",
    "Network",
    "NetworkFileError",
    "NetworkSet",
    "UnsupportedNetworkGraph",
    "encounter_inputs",
    "fleet_advisories",
    "load_networks",
    "load_nnet",
    "load_onnx",
    "pair_advisories",
    "save_nnet",
    "shipped_network_dir",
]
