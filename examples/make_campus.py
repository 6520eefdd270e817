"""Writes examples/campus.json and examples/campus_pavilion.obj (run once from the checkout root; kept to show how the lon/lat were made)."""
import json, math
import numpy as np
from pyproj import Transformer
LAT0, LON0, H0 = 20.57, -100.37, 1857.0
tf = Transformer.from_pipeline(f"+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 +lat_0={LAT0} +lon_0={LON0} +h_0={H0}")
def ll(pts):
    pts = np.asarray(pts, float)
    up = -(pts[:,0]**2+pts[:,1]**2)/(2*6371000.0)
    lon, lat, _ = tf.transform(pts[:,0], pts[:,1], up, direction="INVERSE")
    r = [[round(a, 8), round(b, 8)] for a, b in zip(lon, lat)]
    return r + r[:1]
# A courtyard building (library), 14 m, a hall (string height as OSM gives it), a low annex without height.
library = [[-30, 5], [0, 5], [0, 35], [-30, 35]]
court = [[-22, 13], [-8, 13], [-8, 27], [-22, 27]]
hall = [[8, 10], [30, 14], [27, 30], [6, 26]]
annex_a = [[8, -20], [20, -20], [20, -12], [8, -12]]
annex_b = [[24, -20], [32, -20], [32, -10], [24, -10]]
gj = {"type": "FeatureCollection", "features": [
  {"type": "Feature", "properties": {"name": "library", "height": 14}, "geometry": {"type": "Polygon", "coordinates": [ll(library), ll(court)]}},
  {"type": "Feature", "properties": {"name": "hall", "height": "9.5"}, "geometry": {"type": "Polygon", "coordinates": [ll(hall)]}},
  {"type": "Feature", "properties": {"name": "annex"}, "geometry": {"type": "MultiPolygon", "coordinates": [[ll(annex_a)], [ll(annex_b)]]}},
]}
# A lawn mound south-west of the library: 1.6 m high, 2 m cells.
n = 13
xs = -40 + 2.0*np.arange(n); ys = -30 + 2.0*np.arange(n)
cx, cy = -28.0, -18.0
el = [[round(1.6*math.cos(math.pi*math.hypot(x-cx, y-cy)/22.0)**2, 2) if math.hypot(x-cx, y-cy) < 11 else 0.0 for x in xs] for y in ys]
req = {
 "location": {"latitude_deg": LAT0, "longitude_deg": LON0, "elevation_m": H0, "timezone": "America/Mexico_City"},
 "time": {"start": "2012-06-23T08:00:00", "end": "2012-06-23T18:00:00", "step_s": 1800},
 "camera": {"position_m": [12.0, -62.0, 42.0], "look_at_m": [-8.0, 6.0, 0.0], "hfov_deg": 65, "width_px": 480, "height_px": 360},
 "scene": {
  "ground": {"color": [0.5, 0.5, 0.48], "z_m": 0.0,
             "heightfield": {"origin_m": [-40.0, -30.0], "cell_m": 2.0, "elevations_m": el}},
  "objects": [
   {"type": "buildings", "geojson": gj, "height_property": "height", "default_height_m": 4.0, "color": [0.75, 0.7, 0.62]},
   {"type": "mesh", "asset": "campus_pavilion.obj", "position_m": [-21.0, -4.0, 0.0], "yaw_deg": 30.0, "scale": 1.0, "up_axis": "z", "color": [0.8, 0.35, 0.25]},
   {"type": "tree", "base_m": [2.0, -8.0, 0.0], "trunk_radius_m": 0.25, "trunk_height_m": 3.0, "crown_radius_m": 2.5, "crown_height_m": 4.0},
   {"type": "tree", "base_m": [-10.0, -6.0, 0.0], "trunk_radius_m": 0.2, "trunk_height_m": 2.5, "crown_radius_m": 2.0, "crown_height_m": 3.5, "crown_shape": "cone"},
   {"type": "cylinder", "base_m": [4.0, 0.0, 0.0], "radius_m": 0.1, "height_m": 5.0, "color": [0.3, 0.3, 0.3]}
  ]},
 "output": {"mask_method": "exact", "images": True}
}
json.dump(req, open("examples/campus.json", "w"), indent=1)
open("examples/campus.json", "a").write("\n")
# The pavilion: a 4 x 4 m square roof on four 3 m posts, a pyramid cap; metres, z up.
V, F = [], []
def box(x0, y0, z0, x1, y1, z1):
    b = len(V)
    V.extend([[x, y, z] for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)])
    for q in [(0,2,3,1),(4,5,7,6),(0,1,5,4),(2,6,7,3),(0,4,6,2),(1,3,7,5)]:
        F.append([b+q[0], b+q[1], b+q[2]]); F.append([b+q[0], b+q[2], b+q[3]])
for sx in (-1.8, 1.5):
    for sy in (-1.8, 1.5):
        box(sx, sy, 0.0, sx+0.3, sy+0.3, 3.0)
box(-2.0, -2.0, 3.0, 2.0, 2.0, 3.3)
b = len(V)
V.extend([[-2,-2,3.3],[2,-2,3.3],[2,2,3.3],[-2,2,3.3],[0,0,4.8]])
for i in range(4):
    F.append([b+i, b+(i+1)%4, b+4])
with open("examples/campus_pavilion.obj", "w") as f:
    f.write("# shadowgt campus example: a pavilion, 4 x 4 m roof on four posts, metres, z up\n")
    for v in V: f.write("v %g %g %g\n" % tuple(v))
    for t in F: f.write("f %d %d %d\n" % tuple(i+1 for i in t))
