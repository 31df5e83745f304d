"""adaptarm's native core (C++ on Pinocchio); see cpp/include/adaptarm/core.hpp."""

import pinocchio  # noqa: F401  (loads libpinocchio_default before the extension)

from ._core import (
    ComputedTorque,
    Controller,
    CraigHsuSastry,
    EgelandAdaptiveCT,
    KimShinAMFC,
    LoopInput,
    Model,
    PDGravity,
    Plant,
    SlotineLi,
    floor_step_us,
    format_csv_rows,
    run,
)

__all__ = [
    "ComputedTorque",
    "Controller",
    "CraigHsuSastry",
    "EgelandAdaptiveCT",
    "KimShinAMFC",
    "LoopInput",
    "Model",
    "PDGravity",
    "Plant",
    "SlotineLi",
    "floor_step_us",
    "format_csv_rows",
    "run",
]
