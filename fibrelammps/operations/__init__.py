"""The run loop's operations (:class:`~fibrelammps.operations.base.Operation`): each is called
at the end of the chunks it asks for, owns its state, and saves and restores it."""

from .adaptive import AdaptiveStep
from .base import Context, Operation
from .breakage import BreakageCheck
from .checkpoint import CheckpointWriter, RunInterrupted
from .progress import ProgressBar
from .rotfric import PythonRotationalFriction
from .solver import ImplicitSolverStats
from .stability import StabilityCheck
from .writers import (BREAK_COLUMNS, CONTACT_COLUMNS, LENGTH_COLUMNS, ORIENTATION_COLUMNS, BreaksWriter,
                      ContactCensus, DumpFile, LengthsWriter, OrientationWriter, length_averages)

__all__ = ["AdaptiveStep", "Context", "Operation", "BreakageCheck", "CheckpointWriter", "RunInterrupted", "ProgressBar",
           "PythonRotationalFriction", "ImplicitSolverStats", "StabilityCheck", "BreaksWriter", "ContactCensus",
           "DumpFile", "LengthsWriter", "OrientationWriter", "length_averages", "LENGTH_COLUMNS", "BREAK_COLUMNS",
           "CONTACT_COLUMNS", "ORIENTATION_COLUMNS"]
