"""mesher: meshes a BREP + manifest (never the dictionary) and exports the mesh."""
