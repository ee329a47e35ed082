// The layout of the views: the 3D view alone ("3d"), the 3D view with the three slices beside it
// ("1+3"), or the four in a grid ("2x2"). layout.css places the views by the body's data-layout;
// the 3D view's render size follows its new area through the session's resize path. `name` is
// the layout to read or set from outside (the URL state), as is SliceViews.crosshair.
export const LAYOUTS = ["3d", "1+3", "2x2"] as const;
export type LayoutName = (typeof LAYOUTS)[number];

export const isLayout = (s: string | null | undefined): s is LayoutName => (LAYOUTS as readonly string[]).includes(s ?? "");

export interface LayoutParts {
  select: HTMLSelectElement; // the chooser in the Dataset panel
  resized(): void; // the 3D view's area changed (Session.resized)
  slices: { shown: boolean }; // SliceViews
}

export class Layout {
  // The user chose another layout.
  onChange = () => {};
  private current: LayoutName = "3d";

  constructor(private readonly parts: LayoutParts) {}

  get name(): LayoutName {
    return this.current;
  }

  // Another layout; a name that is none of LAYOUTS is ignored.
  set name(n: LayoutName) {
    if (!isLayout(n)) return;
    this.current = n;
    document.body.dataset.layout = n;
    this.parts.select.value = n;
    this.parts.slices.shown = n !== "3d";
    this.parts.resized();
  }

  wire(): void {
    this.name = this.current;
    this.parts.select.addEventListener("change", () => {
      this.name = this.parts.select.value as LayoutName;
      this.onChange();
    });
  }
}
