// The Share panel: the page's URL follows the view on screen (urlstate.ts; throttled, replacing
// the history entry), a link opens that view (restored before the first hello, or the default view
// with a toast when the link is not valid), "copy link" gives a link to it (a long one kept by the
// gateway as #view=ID), and "share live" gives a watch link to this session, with the watchers
// counted in the HUD. Opened from a watch link, the page shows the driver's frames and hides the
// panel.
import { datasets, token } from "./api";
import type { Box } from "./camera";
import { clipOffset } from "./clip";
import type { ClipBox } from "./clip-box";
import { byId, checked, numberIn } from "./dom";
import { type GradientEditor, gradientJson } from "./gradient-editor";
import { orientation, showOrientation } from "./panel-dataset";
import { Mode as RenderMode } from "./gen/rendasunder/v1/render_pb";
import type { SessionInfo, ShareState } from "./gen/rendasunder/v1/session_pb";
import type { Hud } from "./hud";
import type { LabelsPanel } from "./panel-labels";
import type { Session } from "./session";
import type { TfEditor } from "./tfeditor";
import { checkView, encodeFragment, INLINE_LIMIT, Mode, parseFragment, throttle, ViewState } from "./urlstate";
import type { Viewer } from "./viewer";

const WRITE_EVERY_MS = 300;

// The layout switch (slice views), when the page has one: read into links and restored from them.
export interface LayoutHook {
  get(): string;
  set(name: string): void;
}

export interface ShareParts {
  session: Session;
  viewer: Viewer;
  editor: TfEditor;
  clip: { normal: [number, number, number] | null };
  clipBox: Pick<ClipBox, "box" | "setBox">;
  gradient: Pick<GradientEditor, "state" | "setLinked">;
  labels: Pick<LabelsPanel, "link" | "restore">;
  hud: Hud;
  toast: (m: string) => void;
}

// The gateway's views (POST /api/v1/views, GET /api/v1/views/ID), with the page's token.
async function views(path: string, body?: string): Promise<unknown> {
  const headers: Record<string, string> = body ? { "Content-Type": "application/json" } : {};
  if (token) headers.Authorization = `Bearer ${token}`;
  const r = await fetch(`/api/v1/views${path}`, { method: body ? "POST" : "GET", headers, body });
  const json = await r.json().catch(() => null);
  if (!r.ok) throw new Error(json?.error?.message ?? `${r.status} ${r.statusText}`);
  return json;
}

export class SharePanel {
  layout: LayoutHook | null = null;
  mode: Mode = "composite"; // the render mode: the page has no switch for it, a link may set it
  private pending: ViewState | null = null; // a linked view, put on screen before the first hello
  private shareToken = "";

  constructor(private readonly parts: ShareParts) {}

  // The render mode for SessionSettings.
  renderMode(): RenderMode {
    return this.mode === "mip" ? RenderMode.MIP : RenderMode.COMPOSITE;
  }

  // Reads the link (before session.start(): a watch link watches instead of driving). Resolves to
  // the dataset the link shows, "" for none.
  async begin(hash = location.hash): Promise<string> {
    let f = parseFragment(hash);
    if (f && "watch" in f) {
      this.parts.session.watch(f.watch);
      document.body.classList.add("watching");
      return "";
    }
    if (f && "stored" in f) {
      try {
        const v = checkView(await views(`/${encodeURIComponent(f.stored)}`));
        f = typeof v === "string" ? { error: v } : { view: v };
      } catch (e) {
        f = { error: `the link's view cannot be had: ${(e as Error).message}` };
      }
    }
    if (f && "error" in f) this.parts.toast(`${f.error}: showing the default view`);
    if (!f || !("view" in f)) return "";
    this.pending = f.view;
    return f.view.dataset;
  }

  // Puts the linked view on screen, once, if it is of the dataset chosen (session.beforeHello).
  restore(): void {
    const v = this.pending, { session, viewer, editor, toast } = this.parts;
    this.pending = null;
    if (!v || !session.dataset || !session.box) return;
    if (v.dataset !== session.dataset.id) return toast(`the link's dataset "${v.dataset}" is not served here: showing ${session.dataset.id}`);
    viewer.cam = v.camera;
    if (v.tf) {
      const select = byId<HTMLSelectElement>("preset");
      if ([...select.options].some((o) => o.value === v.tf?.preset)) {
        editor.state = { ...v.tf, opacity: v.tf.opacity.map(([a, b]) => [a, b]) };
        select.value = v.tf.preset;
        byId<HTMLInputElement>("window").value = String(Math.round(v.tf.window * 100));
        byId<HTMLInputElement>("level").value = String(Math.round(v.tf.level * 100));
        editor.draw();
      } else toast(`the link's colour map "${v.tf.preset}" is not served here: showing the default`);
    }
    if (v.tf?.gradient_opacity) this.setGradient(v.tf.gradient_opacity);
    byId<HTMLInputElement>("shading").checked = v.shading;
    this.mode = v.mode;
    this.setClip(v.clip, session.box);
    if (v.clip_box) this.parts.clipBox.setBox({ lo: v.clip_box.min, hi: v.clip_box.max });
    if (v.labels) this.parts.labels.restore(v.labels);
    if (v.layout) this.layout?.set(v.layout);
  }

  // The view on screen, or null before a dataset (or while watching).
  view(): ViewState | null {
    const { session, viewer, editor, clip, clipBox, gradient } = this.parts;
    if (!session.dataset || session.watchToken) return null;
    const { preset, window, level, opacity } = editor.state;
    const v: ViewState = {
      v: 1, dataset: session.dataset.id, camera: viewer.cam, shading: checked("shading"), mode: this.mode,
      tf: { preset, window, level, opacity, ...gradientJson(gradient.state) }, // the curve as the renderer has it
    };
    if (clip.normal) v.clip = { normal: clip.normal, depth: numberIn("clip-depth") / 100 };
    if (clipBox.box) v.clip_box = { min: clipBox.box.lo, max: clipBox.box.hi };
    const labels = this.parts.labels.link();
    if (labels) v.labels = labels;
    const layout = this.layout?.get();
    if (layout) v.layout = layout;
    return v;
  }

  wire(): void {
    const { session } = this.parts;
    session.onSent = throttle(() => this.write(), WRITE_EVERY_MS);
    byId("copy-link").addEventListener("click", () => this.copyLink());
    byId("share-live").addEventListener("click", () => session.share(!this.shareToken, checked("allow-takeover")));
    byId("allow-takeover").addEventListener("change", () => {
      if (this.shareToken) session.share(true, checked("allow-takeover"));
    });
  }

  // The link to the view on screen: inline, or kept by the gateway when long.
  async link(): Promise<string> {
    const v = this.view();
    if (!v) throw new Error("no view yet");
    const base = location.origin + location.pathname; // never the page's ?token=: that is the user's own
    const inline = encodeFragment(v);
    if (inline.length <= INLINE_LIMIT) return `${base}#${inline}`;
    const f = parseFragment(inline); // the view to the digits a link keeps: half the JSON
    const { id } = (await views("", JSON.stringify(f && "view" in f ? f.view : v))) as { id: string };
    return `${base}#view=${id}`;
  }

  // The driver's share: its watch link and watchers; every watcher's too.
  shared(s: ShareState): void {
    this.shareToken = s.token;
    this.parts.hud.watchers = s.watchers;
    if (this.parts.session.watchToken) return this.showWatching(s.allowTakeover);
    byId("share-live").textContent = s.token ? "stop sharing" : "share live";
    byId("share-state").textContent = s.token ? `${s.watchers} of at most ${s.maxWatchers} watching` : "";
    if (s.token) this.offer(`${location.origin}${location.pathname}#watch=${s.token}`, "watch link");
  }

  // A watch link's session has begun (or begun again).
  watching(info: SessionInfo): void {
    document.body.classList.add("watching");
    this.showWatching(this.parts.session.mayTakeOver);
    if (!info.dataset) return;
    const id = info.dataset.id;
    byId("watching").dataset.dataset = id;
    // The gizmo's letters as the driver sees them (the watcher's page loads no dataset itself).
    datasets().then((all) => {
      const d = all.find((x) => x.id === id);
      if (d) showOrientation(orientation(d), this.parts.viewer);
    }).catch(() => {}); // without the listing, the volume's own axes stay
  }

  private showWatching(mayTakeOver: boolean): void {
    const banner = byId("watching");
    banner.hidden = false;
    banner.textContent = mayTakeOver ? "watching a shared session · you may steer" : "watching a shared session";
    this.parts.viewer.controls.enabled = mayTakeOver;
  }

  private write(): void {
    const v = this.view();
    if (v) history.replaceState(history.state, "", `#${encodeFragment(v)}`);
  }

  private async copyLink(): Promise<void> {
    try {
      this.offer(await this.link(), "link");
    } catch (e) {
      this.parts.toast(`cannot make a link: ${(e as Error).message}`);
    }
  }

  // Shows a link in the panel, selected, and copies it where the page may.
  private offer(url: string, what: string): void {
    const out = byId<HTMLInputElement>("share-link");
    out.hidden = false;
    out.value = url;
    out.select();
    navigator.clipboard?.writeText(url).then(
      () => this.parts.toast(`${what} copied`),
      () => this.parts.toast(`copy the ${what} from the box`),
    );
  }

  // A link's gradient-opacity curve, on (the panel's switch and canvas as its change shows them).
  private setGradient(points: [number, number][]): void {
    byId<HTMLInputElement>("gradient").checked = true;
    byId("gradient-tf").hidden = false;
    this.parts.gradient.setLinked(points);
  }

  private setClip(c: ViewState["clip"], box: Box): void {
    const normal = c ? c.normal : null;
    this.parts.clip.normal = normal;
    byId<HTMLInputElement>("clip").checked = normal !== null;
    byId<HTMLInputElement>("clip-depth").value = String(Math.round((c?.depth ?? 0) * 100));
    this.parts.viewer.setClip(normal, normal ? clipOffset(normal, box, numberIn("clip-depth") / 100) : 0, box);
  }
}
