// The gateway's REST API (/api/v1), with the bearer token when the page was opened with ?token=.
import type { Cam } from "./camera";
import type { TfJson } from "./codec";
import type { Keyframe } from "./paths";

export const token = new URLSearchParams(location.search).get("token") ?? "";

export class ApiError extends Error {
  constructor(readonly code: string, message: string) {
    super(message);
  }
}

async function api<T>(path: string, init: RequestInit = {}): Promise<T> {
  const headers = new Headers(init.headers);
  if (token) headers.set("Authorization", `Bearer ${token}`);
  if (init.body && typeof init.body === "string") headers.set("Content-Type", "application/json");
  const r = await fetch(`/api/v1${path}`, { ...init, headers });
  if (!r.ok) {
    let code = "unavailable", message = `${r.status} ${r.statusText}`;
    try {
      const e = (await r.json()).error;
      code = e.code;
      message = e.message;
    } catch { /* not our JSON: keep the status line */ }
    throw new ApiError(code, message);
  }
  const type = r.headers.get("content-type") ?? "";
  return (type.includes("json") ? r.json() : r.blob()) as Promise<T>;
}

export interface DatasetInfo {
  id: string;
  dims: number[];
  spacing: number[];
  bits: number;
  bytes: number;
  value_max: number;
  histogram: { bins: number; range: [number, number]; counts: number[] };
  default_preset: string; // the first colour map and opacity curve, a preset name
  default_camera: Cam; // the first view
}

export interface PathSummary {
  id: string;
  name: string;
  builtin: boolean;
  duration: number;
  frames: number;
}

export interface Job {
  id: string;
  status: "queued" | "running" | "done" | "failed" | "cancelled";
  done: number;
  total: number;
  progress: number;
  error?: string;
  zip?: string;
  mp4?: string;
}

export interface JobRequest {
  path: string;
  dataset: string;
  width: number;
  height: number;
  fps: number;
  tf: TfJson;
  settings: { shading: boolean };
}

export interface SnapshotRequest {
  camera: Cam;
  tf: TfJson;
  format: "png" | "jpeg";
  width: number;
  height: number;
  shading: boolean;
}

export const datasets = () => api<{ datasets: DatasetInfo[] }>("/datasets").then((r) => r.datasets);
export const presets = (bits: number) =>
  api<{ presets: Record<string, TfJson> }>(`/presets?bits=${bits}`).then((r) => r.presets);
export const paths = () => api<{ flightpaths: PathSummary[] }>("/flightpaths").then((r) => r.flightpaths);
export const savePath = (name: string, dataset: string, keyframes: Keyframe[]) =>
  api<PathSummary>("/flightpaths", { method: "POST", body: JSON.stringify({ name, dataset, keyframes }) });
export const renamePath = (id: string, name: string) =>
  api<PathSummary>(`/flightpaths/${encodeURIComponent(id)}`, { method: "PATCH", body: JSON.stringify({ name }) });
export const deletePath = (id: string) => api<void>(`/flightpaths/${encodeURIComponent(id)}`, { method: "DELETE" });
export const startJob = (body: JobRequest) => api<Job>("/jobs", { method: "POST", body: JSON.stringify(body) });
export const job = (id: string) => api<Job>(`/jobs/${id}`);
export const cancelJob = (id: string) => api<Job>(`/jobs/${id}`, { method: "DELETE" });
export const snapshot = (dataset: string, body: SnapshotRequest) =>
  api<Blob>(`/datasets/${encodeURIComponent(dataset)}/snapshot`, { method: "POST", body: JSON.stringify(body) });
