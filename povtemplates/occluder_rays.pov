#declare OccluderRays = mesh2 { vertex_vectors { ${vertex_count}, ${vertices} } face_indices { ${face_count}, ${faces} } }
