sphere { <0, 0, 0>, 1 scale <${sx}, ${sy}, ${sz}> translate <${x}, ${y}, ${z}> Material(<${r}, ${g}, ${b}>) }
