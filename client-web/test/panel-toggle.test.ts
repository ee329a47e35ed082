// @vitest-environment happy-dom
// The panel's button: a narrow window starts with the panel collapsed, then each click turns it.
import { describe, expect, it } from "vitest";
import { PanelToggle } from "../src/panel-toggle";

function parts(): { panel: HTMLElement; button: HTMLButtonElement } {
  return { panel: document.createElement("aside"), button: document.createElement("button") };
}

describe("panel toggle", () => {
  it("starts collapsed when asked (a narrow window) and opens and closes on clicks", () => {
    const { panel, button } = parts();
    const toggle = new PanelToggle(panel, button);
    toggle.wire(true);
    expect(panel.classList.contains("collapsed")).toBe(true);
    expect(button.getAttribute("aria-expanded")).toBe("false");
    button.click();
    expect(toggle.collapsed).toBe(false);
    expect(button.getAttribute("aria-expanded")).toBe("true");
    button.click();
    expect(toggle.collapsed).toBe(true);
  });

  it("starts open in a wide window", () => {
    const { panel, button } = parts();
    new PanelToggle(panel, button).wire(false);
    expect(panel.classList.contains("collapsed")).toBe(false);
    expect(button.getAttribute("aria-expanded")).toBe("true");
  });
});
