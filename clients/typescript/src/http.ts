/** The transport shared by both clients: API key header, a timeout per attempt, retry with
 * exponential backoff (and the server's Retry-After) on 503 and on network errors and timeouts. */

import { UnavailableError, errorFor } from "./errors.js";

export interface ClientOptions {
  /** Base URL, e.g. `http://127.0.0.1:8100` (kg_api) or `http://127.0.0.1:8300` (planner). */
  baseUrl?: string;
  /** Sent as `X-API-Key` (kg_api's `EVENTKG_API_KEY`). */
  apiKey?: string;
  /** Milliseconds per attempt (default 10000). */
  timeoutMs?: number;
  /** Attempts after the first, on 503 / network error / timeout (default 3). */
  retries?: number;
  /** First backoff in ms, doubled per attempt with jitter (default 250). */
  backoffMs?: number;
  /** Cap of every wait in ms, Retry-After included (default 5000). */
  maxBackoffMs?: number;
  /** The fetch to use (default globalThis.fetch). */
  fetch?: typeof globalThis.fetch;
}

export interface RetryPolicy {
  timeoutMs: number;
  retries: number;
  backoffMs: number;
  maxBackoffMs: number;
}

export function retryPolicy(opts: ClientOptions): RetryPolicy {
  return {
    timeoutMs: opts.timeoutMs ?? 10_000,
    retries: opts.retries ?? 3,
    backoffMs: opts.backoffMs ?? 250,
    maxBackoffMs: opts.maxBackoffMs ?? 5_000,
  };
}

/** Retry-After as seconds, or as an HTTP date. */
export function parseRetryAfter(value: string | null): number | undefined {
  if (value === null || value.trim() === "") return undefined;
  const s = Number(value);
  if (Number.isFinite(s)) return Math.max(0, s);
  const at = Date.parse(value);
  return Number.isNaN(at) ? undefined : Math.max(0, (at - Date.now()) / 1000);
}

export function backoffDelayMs(policy: RetryPolicy, attempt: number, retryAfterS?: number): number {
  if (retryAfterS !== undefined) return Math.min(retryAfterS * 1000, policy.maxBackoffMs);
  const base = Math.min(policy.backoffMs * 2 ** attempt, policy.maxBackoffMs);
  return base * (0.5 + Math.random() / 2);
}

const sleep = (ms: number) => new Promise((resolve) => setTimeout(resolve, ms));

/** A fetch for openapi-fetch: retries, per-attempt timeout, and no error mapping (left to `unwrap`). */
export function retryingFetch(policy: RetryPolicy, inner: typeof globalThis.fetch = globalThis.fetch) {
  return async (request: Request): Promise<Response> => {
    const what = `${request.method} ${new URL(request.url).pathname}`;
    let lastError: unknown;
    for (let attempt = 0; ; attempt++) {
      let retryAfterS: number | undefined;
      try {
        const response = await inner(request.clone(), { signal: AbortSignal.timeout(policy.timeoutMs) });
        if (response.status !== 503 || attempt >= policy.retries || isReadiness(request)) return response;
        retryAfterS = parseRetryAfter(response.headers.get("Retry-After"));
        await response.body?.cancel();
      } catch (err) {
        lastError = err;
        if (attempt >= policy.retries) {
          const reason = err instanceof Error && err.name === "TimeoutError"
            ? `no answer within ${policy.timeoutMs} ms` : `unreachable (${String(err)})`;
          throw new UnavailableError(`${what}: ${reason} after ${attempt + 1} attempts`, { cause: lastError });
        }
      }
      await sleep(backoffDelayMs(policy, attempt, retryAfterS));
    }
  };
}

// Not ready is an answer (a 503 whose body says why), not something to wait out.
function isReadiness(request: Request): boolean {
  return new URL(request.url).pathname.endsWith("/readyz");
}

/** openapi-fetch's `{data, error, response}` -> the data, or the typed error. */
export async function unwrap<T>(
  call: Promise<{ data?: T; error?: unknown; response: Response }>,
  okStatuses: number[] = [200],
): Promise<T> {
  const { data, error, response } = await call;
  if (okStatuses.includes(response.status)) {
    return (data ?? error) as T;
  }
  const what = `${response.url ? `${new URL(response.url).pathname}` : "request"}`;
  throw errorFor(response.status, error, what, parseRetryAfter(response.headers.get("Retry-After")));
}

export function headers(apiKey: string | undefined): Record<string, string> {
  return apiKey ? { "X-API-Key": apiKey } : {};
}
