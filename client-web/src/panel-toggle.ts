// The side panel's button: the panel slides over the view and back. A narrow window (a phone)
// starts with it collapsed, so that the view comes first; after that only the button moves it, and
// its state holds through resizes, rotations and reconnects for as long as the page lives.
export const NARROW = "(max-width: 699px)";

export class PanelToggle {
  constructor(private readonly panel: HTMLElement, private readonly button: HTMLElement) {}

  get collapsed(): boolean {
    return this.panel.classList.contains("collapsed");
  }

  wire(collapsed = matchMedia(NARROW).matches): void {
    this.set(collapsed);
    this.button.addEventListener("click", () => this.set(!this.collapsed));
  }

  set(collapsed: boolean): void {
    this.panel.classList.toggle("collapsed", collapsed);
    this.button.setAttribute("aria-expanded", String(!collapsed));
  }
}
