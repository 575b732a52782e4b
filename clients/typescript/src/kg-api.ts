/** Client of the knowledge service (kg_api): retrieval, graph lookups, statistics, readiness. */

import createClient from "openapi-fetch";

import type { components, paths } from "./generated/kg-api.js";
import { type ClientOptions, headers, retryPolicy, retryingFetch, unwrap } from "./http.js";

type S = components["schemas"];
export type Dataset = S["Dataset"];
export type Mode = S["Mode"];
export type RetrieveRequest = S["RetrieveRequest"];
export type RetrieveResponse = S["RetrieveResponse"];
export type BatchRetrieveResponse = S["BatchRetrieveResponse"];
export type StartRequest = S["StartRequest"];
export type StartResponse = S["StartResponse"];
export type EventResponse = S["EventResponse"];
export type TaskResponse = S["TaskResponse"];
export type ConceptNextResponse = S["ConceptNextResponse"];
export type ConceptEndsResponse = S["ConceptEndsResponse"];
export type EndsNear = S["EndsNear"];
export type StatsResponse = S["StatsResponse"];
export type Readiness = S["Readiness"];
export type Hit = S["Hit"];
export type Transition = S["Transition"];

export const DEFAULT_KG_API_URL = "http://127.0.0.1:8100";

/** A request's fields without `Left`, per shape (the requests are one shape per mode): a fused
 * request has no `dataset` (the document allows null there, which the typed fetch does not send). */
type Sendable<T, Left extends PropertyKey = never> = T extends { mode: "separate" } ? Omit<T, Left>
  : Omit<T, Left | "dataset">;

/** One query of a batch: mode fused (the default) without a dataset, or separate with one. */
export type RetrieveQuery = Sendable<RetrieveRequest>;
/** Options of a retrieval besides the text: k (default 5), mode (fused, the default, without a
 * dataset | separate with one), successors per hit (default 5), ends (each hit's concept's end
 * knowledge, default false). */
export type RetrieveOptions = Sendable<RetrieveRequest, "text">;
export type StartOptions = Sendable<StartRequest, "task">;

export class KgApiClient {
  private readonly http;

  constructor(opts: ClientOptions = {}) {
    this.http = createClient<paths>({
      baseUrl: opts.baseUrl ?? DEFAULT_KG_API_URL,
      headers: headers(opts.apiKey),
      fetch: retryingFetch(retryPolicy(opts), opts.fetch),
    });
  }

  /** The k events most similar to the subtask just done, each with what followed it (by count). */
  retrieve(text: string, opts: RetrieveOptions = {}): Promise<RetrieveResponse> {
    return unwrap(this.http.POST("/v1/retrieve", { body: { text, ...opts } }));
  }

  /** Many retrievals in one request; results in the queries' order. */
  retrieveBatch(queries: RetrieveQuery[]): Promise<BatchRetrieveResponse> {
    return unwrap(this.http.POST("/v1/retrieve/batch", { body: { queries } }));
  }

  /** At the start of a task: the most similar coarse tasks and their first subtasks. */
  retrieveStart(task: string, opts: StartOptions = {}): Promise<StartResponse> {
    return unwrap(this.http.POST("/v1/retrieve/start", { body: { task, ...opts } }));
  }

  /** One event with its successors and predecessors (at most `limit` each). */
  event(uid: string, limit?: number): Promise<EventResponse> {
    return unwrap(this.http.GET("/v1/events/{uid}", {
      params: { path: { uid }, query: limit === undefined ? {} : { limit } },
    }));
  }

  /** One task with its ordered subtasks. */
  task(uid: string): Promise<TaskResponse> {
    return unwrap(this.http.GET("/v1/tasks/{uid}", { params: { path: { uid } } }));
  }

  /** The conceptualised successor distribution of a concept (key + dataset). */
  conceptNext(key: string, dataset: Dataset, limit?: number): Promise<ConceptNextResponse> {
    return unwrap(this.http.GET("/v1/concepts/{key}/next", {
      params: { path: { key }, query: { dataset, ...(limit === undefined ? {} : { limit }) } },
    }));
  }

  /** What a concept looks like when it is done: where its steps end (ENDS_NEAR) and how long they last. */
  conceptEnds(key: string, dataset: Dataset): Promise<ConceptEndsResponse> {
    return unwrap(this.http.GET("/v1/concepts/{key}/ends", { params: { path: { key }, query: { dataset } } }));
  }

  /** Node and relationship counts, the embedding model, per-dataset D_avg. */
  stats(): Promise<StatsResponse> {
    return unwrap(this.http.GET("/v1/stats"));
  }

  /** Readiness: `status` is "ready" or "unavailable" (a 503 is returned, not thrown, and not retried). */
  ready(): Promise<Readiness> {
    return unwrap(this.http.GET("/readyz"), [200, 503]) as Promise<Readiness>;
  }
}
