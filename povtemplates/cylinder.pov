cylinder { <${x}, ${y0}, ${z}>, <${x}, ${y1}, ${z}>, ${radius} Material(<${r}, ${g}, ${b}>) }
