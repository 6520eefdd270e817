box { <${x0}, ${y0}, ${z0}>, <${x1}, ${y1}, ${z1}> rotate <0, ${rot_y}, 0> translate <${tx}, ${ty}, ${tz}> ${material} }
