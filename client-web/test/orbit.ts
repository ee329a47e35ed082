// Cameras for the tests: the core's orbit_camera (azimuth about +Y from +Z, elevation towards +Y,
// distance in half diagonals of the box). The page takes its first view from the gateway.
import { add, Box, Cam, centre, halfDiagonal, scale, V3 } from "../src/camera";

export function orbitCamera(box: Box, azimuthDeg: number, elevationDeg: number, distance: number, fov = 30): Cam {
  const az = (azimuthDeg * Math.PI) / 180, el = (elevationDeg * Math.PI) / 180;
  const dir: V3 = [Math.sin(az) * Math.cos(el), Math.sin(el), Math.cos(az) * Math.cos(el)];
  const up: V3 = [-Math.sin(az) * Math.sin(el), Math.cos(el), -Math.cos(az) * Math.sin(el)];
  const c = centre(box);
  return { eye: add(c, scale(dir, distance * halfDiagonal(box))), center: c, up, fov };
}
