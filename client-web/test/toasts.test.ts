// @vitest-environment happy-dom
// Error messages come from the gateway, the cluster and the network: a toast shows one as text, so
// markup in it (a dataset's name, a path, an attacker's) stays characters and never becomes elements.
import { describe, expect, it } from "vitest";
import { MAX_TOASTS, toaster } from "../src/hud";

const MARKUP = `unknown dataset '<img src=x onerror="window.pwned = 1">' <b>bold</b>`;

describe("toasts", () => {
  it("shows a message with markup as text", () => {
    const container = document.createElement("div");
    toaster(container)(MARKUP);
    expect(container.children).toHaveLength(1);
    const toast = container.children[0];
    expect(toast.textContent).toBe(MARKUP);
    expect(toast.children).toHaveLength(0); // no <img>, no <b>
    expect(container.querySelector("img")).toBeNull();
  });
});

describe("a burst of toasts", () => {
  it("keeps the newest few, the newest first", () => {
    const container = document.createElement("div");
    const toast = toaster(container);
    for (let i = 0; i < MAX_TOASTS + 4; i++) toast(`message ${i}`);
    expect(container.children).toHaveLength(MAX_TOASTS);
    expect(container.children[0].textContent).toBe(`message ${MAX_TOASTS + 3}`);
    expect(container.children[MAX_TOASTS - 1].textContent).toBe("message 4");
  });
});
