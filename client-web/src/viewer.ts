// The view: the server's frame drawn over the whole canvas (texel for texel, or upsampled when it
// is smaller: frame-plane.ts), three.js overlays drawn on top with the camera the frame was
// rendered from (so they stay in step with the picture), and the three.js camera the user steers,
// which is the one source of camera state.
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { Box, Cam, centre, length, sub, V3 } from "./camera";
import { FramePlane } from "./frame-plane";

const MAX_PIXEL_RATIO = 2;
// OrbitControls zoom by pow(spread ratio, zoomSpeed) for a pinch. At 1 the distance goes as one
// over the fingers' spread, so the picture at the target follows the fingers; the wheel and a
// middle-button drag zoom faster.
const ZOOM_SPEED = 1.5;
const PINCH_ZOOM_SPEED = 1;

export class Viewer {
  readonly renderer: THREE.WebGLRenderer;
  private readonly camera = new THREE.PerspectiveCamera(30, 1, 0.1, 1e6); // what the user steers
  controls: OrbitControls;
  // Orbit-control events, for the page: the user moved or stopped moving the camera.
  onChange = () => {};
  onEnd = () => {};
  private readonly frame = new FramePlane();
  private readonly drawingBuffer = new THREE.Vector2();
  private readonly overlay = new THREE.Scene();
  private readonly overlayCamera = new THREE.PerspectiveCamera(30, 1, 0.1, 1e6); // the frame's
  private readonly gizmoScene = new THREE.Scene();
  private readonly gizmoCamera = new THREE.PerspectiveCamera(40, 1, 0.1, 10);
  private gizmoLabels = new THREE.Group(); // the letters at the axes' ends (setAxisLabels)
  private box: THREE.LineSegments | null = null;
  private readonly clipPlane = new THREE.Mesh(
    new THREE.PlaneGeometry(1, 1),
    new THREE.MeshBasicMaterial({ color: 0x7fb2ff, transparent: true, opacity: 0.12, side: THREE.DoubleSide, depthWrite: false }));
  showBox = true;
  // Marks other parts draw over the frame in world units (the slices' crosshair: slice-marks.ts).
  readonly marks = new THREE.Group();
  // The clip box's edges and handles (clip-box.ts).
  readonly clipBox = new THREE.Group();
  // Something on screen changed since the last draw: a frame, the size, an overlay toggle. The
  // user's camera alone does not redraw: the picture and its overlays move when its frame comes.
  dirty = true;

  constructor(private readonly element: HTMLElement) {
    this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.autoClear = false;
    element.appendChild(this.renderer.domElement);
    this.controls = this.makeControls();
    // Before the controls hear of it (capture, on the canvas's parent): the zoom speed of the
    // gesture that starts.
    element.addEventListener("pointerdown", (e) => {
      this.controls.zoomSpeed = e.pointerType === "touch" ? PINCH_ZOOM_SPEED : ZOOM_SPEED;
    }, { capture: true });
    element.addEventListener("wheel", () => (this.controls.zoomSpeed = ZOOM_SPEED), { capture: true, passive: true });
    this.gizmoScene.add(new THREE.AxesHelper(1));
    this.gizmoScene.add(this.gizmoLabels);
    this.clipPlane.visible = false;
    this.overlay.add(this.clipPlane);
    this.overlay.add(this.marks);
    this.overlay.add(this.clipBox);
    this.resize();
  }

  // OrbitControls take their orbit axis from camera.up when made, so a new up needs new controls.
  private makeControls(): OrbitControls {
    const c = new OrbitControls(this.camera, this.renderer.domElement);
    c.enableDamping = false;
    c.zoomSpeed = ZOOM_SPEED;
    c.addEventListener("change", () => this.onChange());
    c.addEventListener("end", () => this.onEnd());
    return c;
  }

  // The viewport in device pixels (pixel ratio capped): what the server renders at, and exactly the
  // canvas's drawing buffer, so that a full frame is drawn texel for texel.
  resize(): { width: number; height: number } {
    const ratio = Math.min(window.devicePixelRatio || 1, MAX_PIXEL_RATIO);
    const w = this.element.clientWidth, h = this.element.clientHeight;
    this.renderer.setPixelRatio(ratio);
    this.renderer.setSize(w, h, false);
    this.camera.aspect = this.overlayCamera.aspect = w / Math.max(h, 1);
    this.camera.updateProjectionMatrix();
    this.overlayCamera.updateProjectionMatrix();
    this.dirty = true;
    this.renderer.getDrawingBufferSize(this.drawingBuffer);
    return { width: Math.max(1, this.drawingBuffer.x), height: Math.max(1, this.drawingBuffer.y) };
  }

  setVolume(box: Box): void {
    if (this.box) this.overlay.remove(this.box);
    const size = sub(box.hi, box.lo);
    const edges = new THREE.EdgesGeometry(new THREE.BoxGeometry(size[0], size[1], size[2]));
    this.box = new THREE.LineSegments(edges, new THREE.LineBasicMaterial({ color: 0x5c8aa8, transparent: true, opacity: 0.6 }));
    this.box.position.set(...centre(box));
    this.overlay.add(this.box);
    this.dirty = true;
    const diagonal = length(size);
    this.camera.near = this.overlayCamera.near = diagonal / 1000;
    this.camera.far = this.overlayCamera.far = diagonal * 100;
  }

  // The user's camera as the core has it.
  get cam(): Cam {
    const p = this.camera.position, t = this.controls.target, u = this.camera.up;
    return { eye: [p.x, p.y, p.z], center: [t.x, t.y, t.z], up: [u.x, u.y, u.z], fov: this.camera.fov };
  }

  set cam(c: Cam) {
    const up = new THREE.Vector3(...c.up).normalize();
    const newAxis = up.angleTo(this.camera.up) > 1e-3;
    this.camera.position.set(...c.eye);
    this.camera.up.copy(up);
    this.camera.fov = c.fov;
    this.camera.lookAt(...c.center);
    this.camera.updateProjectionMatrix();
    if (newAxis && this.controls.enabled) this.orbit(true);
    this.controls.target.set(...c.center);
  }

  // Orbit mode on (mouse orbits around the target, about the camera's up) or off (fly mode).
  orbit(on: boolean): void {
    const target = this.controls.target.clone();
    this.controls.dispose();
    this.controls = this.makeControls();
    this.controls.target.copy(target);
    this.controls.enabled = on;
  }

  // The gizmo's letters at +x, -x, +y, -y, +z, -z in turn (camera.ts's axisLabels): anatomical
  // (R, L, A, P, S, I) or the volume's own axes; each in its axis's colour, the negative end dimmer.
  setAxisLabels(labels: string[]): void {
    for (const sprite of this.gizmoLabels.children as THREE.Sprite[]) {
      sprite.material.map?.dispose();
      sprite.material.dispose();
    }
    this.gizmoLabels.clear();
    labels.forEach((text, i) => {
      const axis = Math.floor(i / 2), negative = i % 2 === 1;
      const sprite = new THREE.Sprite(new THREE.SpriteMaterial({
        map: labelTexture(text, ["#ff5050", "#50ff50", "#5090ff"][axis]), depthTest: false, opacity: negative ? 0.6 : 1,
      }));
      sprite.position.setComponent(axis, negative ? -1.22 : 1.22);
      sprite.scale.setScalar(0.7);
      this.gizmoLabels.add(sprite);
    });
    this.element.dataset.axes = labels.join(" "); // for the page's tests
    this.dirty = true;
  }

  // The clip plane (keeps dot(normal, p) <= offset) drawn across the volume, or none.
  setClip(normal: V3 | null, offset: number, box: Box): void {
    this.clipPlane.visible = normal !== null;
    if (normal) {
      const n = new THREE.Vector3(...normal).normalize();
      const c = new THREE.Vector3(...centre(box));
      const size = 2 * length(sub(box.hi, box.lo));
      this.clipPlane.scale.set(size, size, 1);
      this.clipPlane.position.copy(c.addScaledVector(n, offset - n.dot(c)));
      this.clipPlane.lookAt(this.clipPlane.position.clone().add(n));
    }
    this.dirty = true;
  }

  // A decoded frame (rows bottom up) and the camera it shows.
  showFrame(image: ImageBitmap, shown: Cam): void {
    this.frame.show(image);
    this.overlayCamera.position.set(...shown.eye);
    this.overlayCamera.up.set(...shown.up);
    this.overlayCamera.fov = shown.fov;
    this.overlayCamera.lookAt(...shown.center);
    this.overlayCamera.updateProjectionMatrix();
    this.dirty = true;
  }

  draw(): void {
    this.dirty = false;
    const r = this.renderer;
    r.setScissorTest(false);
    r.clear();
    r.getDrawingBufferSize(this.drawingBuffer);
    this.frame.fit({ width: this.drawingBuffer.x, height: this.drawingBuffer.y });
    r.render(this.frame.scene, this.frame.camera);
    if ((this.showBox && this.box) || this.clipPlane.visible || this.marks.children.length || this.clipBox.children.length) {
      if (this.box) this.box.visible = this.showBox;
      r.render(this.overlay, this.overlayCamera);
    }
    // Orientation gizmo in the lower right corner, turning with the user's camera.
    const size = 90, w = this.element.clientWidth;
    const dir = new THREE.Vector3().subVectors(this.camera.position, this.controls.target).normalize();
    this.gizmoCamera.position.copy(dir.multiplyScalar(5)); // far enough for the letters too
    this.gizmoCamera.up.copy(this.camera.up);
    this.gizmoCamera.lookAt(0, 0, 0);
    r.setViewport(w - size - 8, 8, size, size);
    r.setScissor(w - size - 8, 8, size, size);
    r.setScissorTest(true);
    r.clearDepth();
    r.render(this.gizmoScene, this.gizmoCamera);
    r.setScissorTest(false);
    r.setViewport(0, 0, w, this.element.clientHeight);
  }
}

// A letter or two on a transparent square, for a sprite.
function labelTexture(text: string, color: string): THREE.CanvasTexture {
  const canvas = document.createElement("canvas");
  canvas.width = canvas.height = 64;
  const g = canvas.getContext("2d");
  if (g) {
    g.font = `bold ${text.length > 1 ? 34 : 46}px sans-serif`;
    g.textAlign = "center";
    g.textBaseline = "middle";
    g.fillStyle = color;
    g.fillText(text, 32, 34);
  }
  return new THREE.CanvasTexture(canvas);
}
