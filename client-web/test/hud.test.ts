import { create } from "@bufbuild/protobuf";
import { describe, expect, it } from "vitest";
import { FrameSchema } from "../src/gen/rendasunder/v1/session_pb";
import { frameLines, rateLine, workerColour } from "../src/hud";

describe("heads-up display text", () => {
  it("gives a frame's size, level, bytes, times and balance", () => {
    const f = create(FrameSchema, {
      width: 1600, height: 1200, resolutionLevel: 2, refined: false, image: new Uint8Array(2048), renderMs: 41.6,
      stats: { measuredBalance: 0.871, workers: [{ worker: 0, projectMs: 10 }, { worker: 9, projectMs: 40 }] },
    });
    const h = frameLines(f, 1.25);
    expect(h.lines).toEqual(["1600×1200 · level 2", "2.0 kB · render 42 ms · decode 1.3 ms", "balance 0.87"]);
    expect(h.workers.map((w) => w.text)).toEqual(["worker 0: 10.0 ms", "worker 9: 40.0 ms"]);
    expect(h.workers.map((w) => w.percent)).toEqual([25, 100]); // of the slowest worker
    expect(h.workers[1].colour).toBe(workerColour(1)); // eight colours, round again
  });

  it("says when a frame is refined, and a balance of 1 without statistics", () => {
    const h = frameLines(create(FrameSchema, { width: 8, height: 6, refined: true }), 0);
    expect(h.lines[0]).toBe("8×6 · level 0 · refined");
    expect(h.lines[2]).toBe("balance 1.00");
    expect(h.workers).toEqual([]);
  });

  it("gives frames in the last second and the latency", () => {
    expect(rateLine(24, 83.4)).toBe("24 fps · latency 83 ms");
  });
});
