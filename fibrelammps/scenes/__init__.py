"""Built-in scenes, by name."""

from .couette import Couette
from .shear_cell import ShearCell
from .single_fibre import SingleFibre

SCENES = {s.name: s for s in (Couette(), ShearCell(), SingleFibre())}
DEFAULT_SCENE = "couette"
