"""Just Noticeable Distortion profile for flat-shaded meshes (Nader et al., IEEE TVCG 2016).

``jnd.profile(mesh, ...)`` returns the per-vertex JND as an array aligned with the mesh file's
vertices; :class:`jnd.Profiler` computes several profiles or visibilities of one mesh.
"""

from .display import Camera, Display
from .mesh import Mesh, load_mesh
from .perception import CSF, Masking, PerceptualModel, Psychometric
from .profiler import Profiler, ProfileResult, profile, profile_details

__all__ = [
    "CSF", "Camera", "Display", "Masking", "Mesh", "PerceptualModel", "ProfileResult", "Profiler", "Psychometric",
    "load_mesh", "profile", "profile_details",
]
