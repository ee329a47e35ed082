import { describe, expect, it } from "vitest";
import { fetchOutput } from "../src/panel-jobs-save";

// Answers as the gateway does: the bytes with the bearer token, a coded 401 without it (a token
// in the query string is not looked at). Records the URLs asked for.
const TOKEN = "s3cret";
const VIDEO = new TextEncoder().encode("an mp4's bytes");

function gateway(asked: string[]): typeof fetch {
  return async (input, init) => {
    asked.push(String(input));
    if (new Headers(init?.headers).get("authorization") !== `Bearer ${TOKEN}`) {
      return new Response(JSON.stringify({ error: { code: "unauthorized", message: "a valid bearer token is required" } }),
        { status: 401, statusText: "Unauthorized", headers: { "content-type": "application/json" } });
    }
    return new Response(VIDEO, { status: 200, headers: { "content-type": "video/mp4" } });
  };
}

describe("a finished job's outputs", () => {
  it("are fetched with the page's token in the header, not the URL", async () => {
    const asked: string[] = [];
    const blob = await fetchOutput("/api/v1/jobs/abc/video.mp4", TOKEN, gateway(asked));
    expect(new Uint8Array(await blob.arrayBuffer())).toEqual(VIDEO);
    expect(asked).toEqual(["/api/v1/jobs/abc/video.mp4"]);
  });

  it("fail with the gateway's message when the token is wrong or missing", async () => {
    await expect(fetchOutput("/api/v1/jobs/abc/video.mp4", "wrong", gateway([]))).rejects.toThrow(
      "a valid bearer token is required");
    await expect(fetchOutput("/api/v1/jobs/abc/video.mp4", "", gateway([]))).rejects.toThrow("bearer token");
  });

  it("keep the status line when the answer is not the gateway's JSON", async () => {
    const proxy: typeof fetch = async () => new Response("<html>bad gateway</html>", { status: 502, statusText: "Bad Gateway" });
    await expect(fetchOutput("/api/v1/jobs/abc/frames.zip", TOKEN, proxy)).rejects.toThrow("502 Bad Gateway");
  });
});
