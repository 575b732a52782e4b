/** Client of the planner service: the next subtask, and a different one after a failure. */

import createClient from "openapi-fetch";

import type { components, paths } from "./generated/planner.js";
import { type ClientOptions, headers, retryPolicy, retryingFetch, unwrap } from "./http.js";

type S = components["schemas"];
export type PlanRequest = S["PlanRequest"];
export type ReplanRequest = S["ReplanRequest"];
export type PlanResponse = S["PlanResponse"];
export type Subtask = S["Subtask"];
export type Candidate = S["Candidate"];
export type PlanMode = S["PlanMode"];
export type PlannerReadiness = S["Readiness"];

export const DEFAULT_PLANNER_URL = "http://127.0.0.1:8300";

export class PlannerClient {
  private readonly http;

  constructor(opts: ClientOptions = {}) {
    this.http = createClient<paths>({
      baseUrl: opts.baseUrl ?? DEFAULT_PLANNER_URL,
      headers: headers(opts.apiKey),
      fetch: retryingFetch(retryPolicy(opts), opts.fetch),
    });
  }

  /** T_{i+1} = policy(D, V, H, L): the next subtask of `task` after `history` (or done). */
  planNext(request: PlanRequest): Promise<PlanResponse> {
    return unwrap(this.http.POST("/v1/plan/next", { body: request }));
  }

  /** After a backtrack: a subtask other than `failed_subtask` (and `earlier_failures`). */
  replan(request: ReplanRequest): Promise<PlanResponse> {
    return unwrap(this.http.POST("/v1/plan/replan", { body: request }));
  }

  /** Ready when the planner's knowledge service answers (a 503 is returned, not thrown). */
  ready(): Promise<PlannerReadiness> {
    return unwrap(this.http.GET("/readyz"), [200, 503]) as Promise<PlannerReadiness>;
  }
}
