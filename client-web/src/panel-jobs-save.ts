// A finished job's MP4 and ZIP as links. With a token the link fetches with it in the
// Authorization header and saves the answer: a plain <a href> download sends no header, and the
// token stays out of query strings (only /ws carries it there). Without a token the browser
// downloads the link itself, straight to the disk.
import { link } from "./dom";

export async function fetchOutput(href: string, token: string, get: typeof fetch = fetch): Promise<Blob> {
  const r = await get(href, { headers: token ? { Authorization: `Bearer ${token}` } : {} });
  if (!r.ok) {
    let message = `${r.status} ${r.statusText}`;
    try {
      message = (await r.json()).error.message;
    } catch { /* not our JSON: keep the status line */ }
    throw new Error(message);
  }
  return r.blob();
}

export function saveBlob(blob: Blob, filename: string): void {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = filename;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 10000);
}

export function outputLink(href: string, text: string, filename: string, token: string,
  toast: (m: string) => void): HTMLAnchorElement {
  const a = link(href, text);
  a.download = filename;
  if (token) {
    a.addEventListener("click", (e) => {
      e.preventDefault();
      fetchOutput(href, token).then((blob) => saveBlob(blob, filename), (err: Error) => toast(err.message));
    });
  }
  return a;
}
