// The web app's API as the page calls it, typed by the types generated from docs/openapi-web.json.
import type { components } from "./generated/api.js";

export type Schemas = components["schemas"];
export type RetrieveResponse = Schemas["RetrieveResponse"];
export type StartResponse = Schemas["StartResponse"];
export type EventResponse = Schemas["EventResponse"];
export type ConceptNextResponse = Schemas["ConceptNextResponse"];
export type PlanRun = Schemas["PlanRun"];
export type OpenedFile = Schemas["OpenedFile"];
export type Episode = Schemas["NavEpisodeRecord"];
export type PlanRecord = Schemas["PlanRecord"];
export type ScanView = Schemas["ScanView"];
export type StatusResponse = Schemas["StatusResponse"];
export type EventRef = Schemas["EventRef"];

/** An answer that is not the one asked for: the envelope's code and message (the HTTP status too). */
export class ApiError extends Error {
  constructor(readonly status: number, readonly code: string, message: string) {
    super(message);
  }
}

type Listener = (error: ApiError) => void;
const listeners: Listener[] = [];

/** Called with every 503 a service answers, so the status banner can show it at once. */
export function onUnavailable(listener: Listener): void {
  listeners.push(listener);
}

async function call<T>(method: "GET" | "POST", path: string, body?: unknown): Promise<T> {
  let response: Response;
  try {
    // A file goes as it is (the browser streams it); anything else as JSON.
    const payload = body === undefined ? undefined : body instanceof Blob ? body : JSON.stringify(body);
    response = await fetch(path, {
      method,
      headers: body === undefined ? {} : { "Content-Type": "application/json" },
      body: payload,
    });
  } catch (cause) {
    throw new ApiError(0, "web_unreachable", `the web app does not answer: ${String(cause)}`);
  }
  if (response.ok) {
    return (await response.json()) as T;
  }
  let code = "http_error";
  let message = `HTTP ${response.status}`;
  try {
    const envelope = (await response.json()) as Schemas["ErrorResponse"];
    code = envelope.error.code;
    message = envelope.error.message;
  } catch {
    // not the envelope: keep the status line
  }
  const error = new ApiError(response.status, code, message);
  if (response.status === 503) {
    listeners.forEach((listener) => listener(error));
  }
  throw error;
}

export type Mode = "fused" | "separate";
export type Dataset = "alfred" | "r2r" | "reverie";

export interface Query {
  text: string;
  mode: Mode;
  dataset: Dataset;
  k: number;
}

function shaped(query: Query): { mode: Mode; dataset?: Dataset } {
  // kg_api refuses a dataset with mode fused (it searches every dataset).
  return query.mode === "separate" ? { mode: "separate", dataset: query.dataset } : { mode: "fused" };
}

export const api = {
  status: () => call<StatusResponse>("GET", "/v1/status"),
  retrieve: (query: Query) =>
    call<RetrieveResponse>("POST", "/v1/retrieve", { text: query.text, k: query.k, successors: 5, ...shaped(query) }),
  retrieveStart: (query: Query) =>
    call<StartResponse>("POST", "/v1/retrieve/start", { task: query.text, k: query.k, ...shaped(query) }),
  event: (uid: string) => call<EventResponse>("GET", `/v1/events/${encodeURIComponent(uid)}`),
  conceptNext: (key: string, dataset: Dataset) =>
    call<ConceptNextResponse>("GET", `/v1/concepts/${encodeURIComponent(key)}/next?dataset=${dataset}`),
  plan: (body: Schemas["PlanRunRequest"]) => call<PlanRun>("POST", "/v1/plan", body),
  /** The file checked by the web app; an episodes file's records are not sent back (the page holds them). */
  openFile: (file: File, dataset: string, split: string) => call<OpenedFile>("POST", "/v1/files?"
    + new URLSearchParams({ name: file.name, dataset, ...(split ? { split } : {}), records: "false" }).toString(), file),
  scan: (scan: string) => call<ScanView>("GET", `/v1/scans/${encodeURIComponent(scan)}`),
};
