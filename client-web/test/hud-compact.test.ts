// @vitest-environment happy-dom
// The HUD on a phone shows only its first two lines: the rest is marked as detail, which the
// compact style hides.
import { create } from "@bufbuild/protobuf";
import { describe, expect, it } from "vitest";
import { FrameSchema } from "../src/gen/rendasunder/v1/session_pb";
import { Hud } from "../src/hud";

describe("compact HUD", () => {
  it("marks all but the rate and the frame's size as detail", () => {
    const el = document.createElement("div");
    const hud = new Hud(el);
    const f = create(FrameSchema, { width: 780, height: 1688, stats: { workers: [{ worker: 0, projectMs: 5 }, { worker: 1, projectMs: 7 }] } });
    hud.frame(f, 1, 1000);
    hud.draw(1000);
    const rows = [...el.children];
    const kept = rows.filter((r) => !r.classList.contains("detail")).map((r) => r.textContent);
    expect(kept).toEqual(["1 fps · latency 0 ms", "780×1688 · level 0"]);
    expect(rows.length).toBe(2 + 2 + 2 * 2); // two kept, bytes and balance, a line and a bar per worker
  });
});
