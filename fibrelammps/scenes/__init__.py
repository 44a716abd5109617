"""Built-in scenes, by name."""

from .shear_cell import ShearCell
from .single_fibre import SingleFibre

SCENES = {s.name: s for s in (ShearCell(), SingleFibre())}
DEFAULT_SCENE = "shear-cell"
