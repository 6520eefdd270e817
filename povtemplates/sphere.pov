sphere { <${x}, ${y}, ${z}>, ${radius} Material(<${r}, ${g}, ${b}>) }
