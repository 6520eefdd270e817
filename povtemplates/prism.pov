prism { linear_sweep linear_spline ${y0}, ${y1}, ${point_count}, ${points} ${material} }
