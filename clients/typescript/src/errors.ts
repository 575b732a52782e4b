/** The services' error envelope `{"error": {"code", "message", "fields"?}}` (and FastAPI's plain
 * `{"detail": ...}`, which some planner answers still have) mapped to typed errors. */

/** One offending field of a 422 answer: where (`loc`, e.g. `["body", "k"]`) and why (`msg`). */
export interface FieldError {
  loc: (string | number)[];
  msg: string;
  type?: string;
}

/** Every error of this client. `status` is the HTTP status (undefined when no answer came). */
export class EventKGError extends Error {
  readonly status: number | undefined;
  readonly code: string | undefined;
  readonly body: unknown;

  constructor(message: string, opts: { status?: number; code?: string; body?: unknown; cause?: unknown } = {}) {
    super(message, opts.cause === undefined ? undefined : { cause: opts.cause });
    this.name = new.target.name;
    this.status = opts.status;
    this.code = opts.code;
    this.body = opts.body;
  }
}

/** 422: the request was refused; `fields` names each offending field. */
export class BadInputError extends EventKGError {
  fields: FieldError[] = [];
}

/** 404: no such event / task / concept (or route). */
export class NotFoundError extends EventKGError {}

/** 401: the service needs an API key and none or a wrong one was sent. */
export class UnauthorizedError extends EventKGError {}

/** 503 (after the retries), or the service could not be reached or did not answer in time. */
export class UnavailableError extends EventKGError {
  /** The last Retry-After the service sent, in seconds. */
  retryAfterS: number | undefined;
}

function asFields(value: unknown): FieldError[] {
  if (!Array.isArray(value)) return [];
  return value
    .filter((f): f is Record<string, unknown> => typeof f === "object" && f !== null)
    .map((f) => ({
      loc: Array.isArray(f.loc) ? (f.loc as (string | number)[]) : [],
      msg: typeof f.msg === "string" ? f.msg : String(f.msg ?? ""),
      ...(typeof f.type === "string" ? { type: f.type } : {}),
    }));
}

/** Reads either envelope: `{"error": {...}}` (kg_api, planner) or `{"detail": str | [...]}` (FastAPI). */
export function parseErrorBody(body: unknown): { code?: string; message?: string; fields: FieldError[] } {
  if (typeof body !== "object" || body === null) {
    return typeof body === "string" && body ? { message: body, fields: [] } : { fields: [] };
  }
  const b = body as Record<string, unknown>;
  if (typeof b.error === "object" && b.error !== null) {
    const e = b.error as Record<string, unknown>;
    return {
      ...(typeof e.code === "string" ? { code: e.code } : {}),
      ...(typeof e.message === "string" ? { message: e.message } : {}),
      fields: asFields(e.fields),
    };
  }
  if (typeof b.detail === "string") return { message: b.detail, fields: [] };
  if (Array.isArray(b.detail)) {
    const fields = asFields(b.detail);
    return { message: "invalid request: " + fields.map((f) => f.loc.join(".")).join(", "), fields };
  }
  return { fields: [] };
}

export function errorFor(status: number, body: unknown, what: string, retryAfterS?: number): EventKGError {
  const { code, message, fields } = parseErrorBody(body);
  const text = `${what}: ${message ?? `HTTP ${status}`}`;
  const opts = { status, body, ...(code === undefined ? {} : { code }) };
  switch (status) {
    case 422: {
      const e = new BadInputError(text, opts);
      e.fields = fields;
      return e;
    }
    case 404:
      return new NotFoundError(text, opts);
    case 401:
      return new UnauthorizedError(text, opts);
    case 503: {
      const e = new UnavailableError(text, opts);
      e.retryAfterS = retryAfterS;
      return e;
    }
    default:
      return new EventKGError(text, opts);
  }
}
