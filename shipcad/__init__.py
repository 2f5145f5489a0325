"""shipcad: ship-structure dictionaries to a clean, watertight BREP and its manifest."""
from .errors import GeometryError, InputError, ShipcadError
from .model import Model

__all__ = ["Model", "InputError", "GeometryError", "ShipcadError"]
__version__ = "0.1.0"
