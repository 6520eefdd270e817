/* Map coordinates → the scene's east/north metres, as the server turns GeoJSON into footprints
 * (shadowgt/geo.py: PROJ's geodetic → geocentric → topocentric pipeline on WGS84, the origin at
 * the request's location and elevation_m, every position at the origin's height). No DOM. */

const A = 6378137.0;              // WGS84 semi-major axis, m
const F = 1 / 298.257223563;      // WGS84 flattening
const E2 = F * (2 - F);           // first eccentricity squared
const RAD = Math.PI / 180;

function geocentric(latDeg, lonDeg, h) {
  const p = latDeg * RAD, l = lonDeg * RAD;
  const n = A / Math.sqrt(1 - E2 * Math.sin(p) ** 2);
  return [(n + h) * Math.cos(p) * Math.cos(l), (n + h) * Math.cos(p) * Math.sin(l), (n * (1 - E2) + h) * Math.sin(p)];
}

/** A converter from [lon, lat] (degrees) to [east, north] metres around an origin {latitude_deg, longitude_deg, elevation_m}. */
export function enuConverter(origin) {
  const lat0 = Number(origin.latitude_deg), lon0 = Number(origin.longitude_deg), h0 = Number(origin.elevation_m) || 0;
  if (!isFinite(lat0) || !isFinite(lon0) || Math.abs(lat0) > 90) return null;
  const o = geocentric(lat0, lon0, h0);
  const sp = Math.sin(lat0 * RAD), cp = Math.cos(lat0 * RAD), sl = Math.sin(lon0 * RAD), cl = Math.cos(lon0 * RAD);
  return ([lon, lat]) => {
    const g = geocentric(lat, lon, h0);
    const dx = g[0] - o[0], dy = g[1] - o[1], dz = g[2] - o[2];
    return [-sl * dx + cl * dy, -sp * cl * dx - sp * sl * dy + cp * dz];
  };
}
