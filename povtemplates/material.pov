Material(<${r}, ${g}, ${b}>)
