// The crosshair in the 3D view: three lines through the crosshair point along the volume's axes,
// and, when asked, the outlines of the three slice planes in their views' colours; in world
// units, drawn over the frame with the camera it was rendered from (viewer.ts's marks).
import * as THREE from "three";
import type { Box, V3 } from "./camera";
import type { Axis } from "./slice-geometry";

// Slicer's colours: sagittal (x) yellow, coronal (y) green, axial (z) red.
export const PLANE_COLOURS: Record<Axis, string> = { 0: "#e8c547", 1: "#5cc36a", 2: "#e05a5a" };

function lines(points: V3[], colour: string, loop: boolean): THREE.Line {
  const geometry = new THREE.BufferGeometry().setFromPoints(points.map((p) => new THREE.Vector3(...p)));
  const material = new THREE.LineBasicMaterial({ color: colour, transparent: true, opacity: 0.9, depthTest: false });
  return loop ? new THREE.LineLoop(geometry, material) : new THREE.LineSegments(geometry, material);
}

// The lines through `point` and, with `planes`, the planes' outlines, all inside `box`.
export function crosshairMarks(point: V3, box: Box, planes: boolean): THREE.Object3D[] {
  const along: V3[] = [];
  for (const a of [0, 1, 2] as Axis[]) {
    const from = [...point] as V3, to = [...point] as V3;
    from[a] = box.lo[a];
    to[a] = box.hi[a];
    along.push(from, to);
  }
  const marks: THREE.Object3D[] = [lines(along, "#ffffff", false)];
  if (!planes) return marks;
  for (const a of [0, 1, 2] as Axis[]) {
    const [u, v] = [0, 1, 2].filter((b) => b !== a);
    const corner = (cu: number, cv: number): V3 => {
      const p = [...point] as V3;
      p[u] = cu;
      p[v] = cv;
      return p;
    };
    const { lo, hi } = box;
    marks.push(lines([corner(lo[u], lo[v]), corner(hi[u], lo[v]), corner(hi[u], hi[v]), corner(lo[u], hi[v])], PLANE_COLOURS[a], true));
  }
  return marks;
}

// Replaces what `group` holds by `marks`, freeing the old ones' buffers.
export function replaceMarks(group: THREE.Group, marks: THREE.Object3D[]): void {
  for (const old of group.children) {
    const line = old as THREE.Line;
    line.geometry.dispose();
    (line.material as THREE.Material).dispose();
  }
  group.clear();
  if (marks.length) group.add(...marks);
}
