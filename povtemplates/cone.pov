cone { <${x}, ${y0}, ${z}>, ${radius0}, <${x}, ${y1}, ${z}>, ${radius1} Material(<${r}, ${g}, ${b}>) }
