"""The two meshes of a case: the finite-volume polyMesh (m, the flow) and the FEM triangles (the
HEDAC potential)."""

from ergosearch.mesh.femmesh import FemMesh, read_msh, triangulate, write_msh
from ergosearch.mesh.fvmesh import FvMesh, infer_grid, read_polymesh, structured_mesh, write_polymesh

__all__ = ["FvMesh", "structured_mesh", "read_polymesh", "write_polymesh", "infer_grid", "FemMesh", "triangulate",
           "read_msh", "write_msh"]
