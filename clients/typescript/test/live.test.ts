/** Against live services started by tests/integration/clients (a real kg_api and planner over a real
 * Neo4j holding a small graph built by the project's ingest). The graph's truth, read with Cypher
 * independently of the services, comes in the JSON file named by EVENTKG_TEST_FACTS. */

import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { describe, it } from "node:test";

import {
  BadInputError,
  KgApiClient,
  NotFoundError,
  PlannerClient,
  type RetrieveOptions,
  UnauthorizedError,
  UnavailableError,
  parseErrorBody,
  type Subtask,
} from "../src/index.js";

function env(name: string): string {
  const value = process.env[name];
  if (!value) throw new Error(`${name} is not set: run these tests through tests/integration/clients`);
  return value;
}

interface Link { uid: string; count: number }
interface Facts {
  event: { uid: string; text: string; dataset: string; successors: Link[]; predecessors: Link[] };
  task: { uid: string; text: string; dataset: string; steps: { i: number; text: string; event: string }[] };
  concept: { key: string; dataset: "alfred" | "r2r" | "reverie"; successors: Link[]; ends: { name: string; count: number }[] };
  labels: Record<string, number>;
  r2r_text: string;
}

const facts = JSON.parse(readFileSync(env("EVENTKG_TEST_FACTS"), "utf8")) as Facts;
const apiKey = env("EVENTKG_API_KEY");
const kg = new KgApiClient({ baseUrl: env("EVENTKG_KG_API_URL"), apiKey, timeoutMs: 30_000 });
const planner = new PlannerClient({ baseUrl: env("EVENTKG_PLANNER_URL"), timeoutMs: 30_000 });

const asMap = (links: { uid: string; count: number }[]) => new Map(links.map((l) => [l.uid, l.count]));

describe("kg_api", () => {
  it("ready", async () => {
    const r = await kg.ready();
    assert.equal(r.status, "ready", JSON.stringify(r.checks));
  });

  it("retrieve: an event's own text finds it first, with its successors by count", async () => {
    const { hits } = await kg.retrieve(facts.event.text, { k: 3, successors: 5 });
    assert.equal(hits.length, 3);
    const top = hits[0]!;
    assert.equal(top.event.uid, facts.event.uid);
    assert.ok(top.score > 0.99, `score ${top.score}`);
    const truth = asMap(facts.event.successors);
    assert.deepEqual(top.successors.map((s) => s.count),
      facts.event.successors.map((s) => s.count).slice(0, 5));
    for (const s of top.successors) assert.equal(truth.get(s.event.uid), s.count, s.event.uid);
  });

  it("retrieve separate: only the dataset's own events", async () => {
    const { hits } = await kg.retrieve(facts.r2r_text, { k: 5, mode: "separate", dataset: "r2r" });
    assert.equal(hits.length, 5);
    assert.ok(hits.every((h) => h.event.dataset === "r2r"));
    assert.equal(hits[0]!.event.text, facts.r2r_text);
  });

  it("retrieveBatch: one result per query, in order", async () => {
    const { results } = await kg.retrieveBatch([
      { text: facts.event.text, k: 1 },
      { text: facts.r2r_text, k: 2, mode: "separate", dataset: "r2r" },
    ]);
    assert.equal(results.length, 2);
    assert.equal(results[0]!.hits[0]!.event.uid, facts.event.uid);
    assert.equal(results[1]!.hits.length, 2);
  });

  it("retrieveStart: a task's own instruction finds it, with its first subtask", async () => {
    const { hits } = await kg.retrieveStart(facts.task.text, { k: 3, mode: "separate", dataset: "alfred" });
    const same = hits.find((h) => h.task.uid === facts.task.uid);
    assert.ok(same, JSON.stringify(hits.map((h) => h.task.uid)));
    assert.equal(same.first?.event.uid, facts.task.steps[0]!.event);
  });

  it("event: successors and predecessors as in the recorded sequences", async () => {
    const r = await kg.event(facts.event.uid, 1000);
    assert.equal(r.event.text, facts.event.text);
    assert.deepEqual(asMap(r.successors.map((s) => ({ uid: s.event.uid, count: s.count }))),
      asMap(facts.event.successors));
    assert.deepEqual(asMap(r.predecessors.map((s) => ({ uid: s.event.uid, count: s.count }))),
      asMap(facts.event.predecessors));
  });

  it("task: a uid with slashes and colons, its ordered steps", async () => {
    const r = await kg.task(facts.task.uid);
    assert.deepEqual(r.steps.map((s) => [s.i, s.text, s.event.uid]),
      facts.task.steps.map((s) => [s.i, s.text, s.event]));
  });

  it("conceptNext: a key with a space, counts as aggregated from the steps", async () => {
    const r = await kg.conceptNext(facts.concept.key, facts.concept.dataset, 1000);
    assert.equal(r.concept.key, facts.concept.key);
    assert.deepEqual(asMap(r.successors.map((s) => ({ uid: s.concept.uid, count: s.count }))),
      asMap(facts.concept.successors));
    assert.equal(r.out_count, facts.concept.successors.reduce((a, s) => a + s.count, 0));
  });

  it("conceptEnds: where the concept's steps end, by count", async () => {
    const r = await kg.conceptEnds(facts.concept.key, facts.concept.dataset);
    assert.equal(r.concept.key, facts.concept.key);
    assert.deepEqual(r.ends.objects.map((o) => ({ name: o.name, count: o.count })), facts.concept.ends);
    assert.ok(r.ends.known > 0 && r.ends.source);
    const hits = await kg.retrieve(facts.event.text, { k: 2, ends: true });
    assert.ok(hits.hits.every((h) => h.ends !== null && h.ends !== undefined && h.ends.concept));
    await assert.rejects(kg.conceptEnds("NoSuchAction nothing", "alfred"), NotFoundError);
  });

  it("stats: the node counts per label", async () => {
    const r = await kg.stats();
    for (const [label, n] of Object.entries(facts.labels)) assert.equal(r.labels[label], n, label);
    assert.equal(r.model.dimension, 384);
  });

  it("422: BadInputError naming the field", async () => {
    await assert.rejects(kg.retrieve("pick up the apple", { k: 0 }), (e: unknown) => {
      assert.ok(e instanceof BadInputError);
      assert.equal(e.status, 422);
      assert.equal(e.code, "bad_input");
      assert.ok(e.fields.some((f) => f.loc.join(".") === "body.k"), JSON.stringify(e.fields));
      return true;
    });
    // The types refuse separate without a dataset; the service does too, with a 422.
    await assert.rejects(kg.retrieve("go to the kitchen", { mode: "separate" } as unknown as RetrieveOptions),
      BadInputError);
  });

  it("404: NotFoundError", async () => {
    await assert.rejects(kg.event("alfred:e:0000000000000000"), (e: unknown) => {
      assert.ok(e instanceof NotFoundError);
      assert.equal(e.code, "not_found");
      return true;
    });
    await assert.rejects(kg.conceptNext("NoSuchAction nothing", "alfred"), NotFoundError);
  });

  it("401 without the API key, 200 with it as sent by the client", async () => {
    const anonymous = new KgApiClient({ baseUrl: env("EVENTKG_KG_API_URL"), retries: 0 });
    await assert.rejects(anonymous.stats(), UnauthorizedError);
  });

  it("timeout: UnavailableError once every attempt ran out of time", async () => {
    const hasty = new KgApiClient({ baseUrl: env("EVENTKG_KG_API_URL"), apiKey, timeoutMs: 1, retries: 1,
      backoffMs: 1 });
    await assert.rejects(hasty.retrieveBatch(Array.from({ length: 64 }, (_, i) => ({ text: `walk ${i} steps` }))),
      (e: unknown) => e instanceof UnavailableError && /no answer within 1 ms after 2 attempts/.test(e.message));
  });
});

describe("kg_api without Neo4j", () => {
  const downUrl = env("EVENTKG_DOWN_KG_API_URL");

  async function storeErrors(): Promise<number> {
    const text = await (await fetch(`${downUrl}/metrics`)).text();
    return [...text.matchAll(/^kg_api_store_errors_total\{[^}]*\} (\S+)$/gm)].reduce((a, m) => a + Number(m[1]), 0);
  }

  it("503: retried with Retry-After, then UnavailableError", async () => {
    const client = new KgApiClient({ baseUrl: downUrl, retries: 2, maxBackoffMs: 300 });
    const before = await storeErrors();
    const t0 = Date.now();
    await assert.rejects(client.stats(), (e: unknown) => {
      assert.ok(e instanceof UnavailableError);
      assert.equal(e.status, 503);
      assert.equal(e.code, "store_unavailable");
      assert.equal(e.retryAfterS, 1);
      return true;
    });
    // Two waits, each Retry-After (1 s) capped at 300 ms; three requests reached the service.
    assert.ok(Date.now() - t0 >= 550, `${Date.now() - t0} ms`);
    assert.equal(await storeErrors() - before, 3);
  });

  it("ready: not ready is an answer, not an error", async () => {
    const r = await new KgApiClient({ baseUrl: downUrl }).ready();
    assert.equal(r.status, "unavailable");
  });

  it("unreachable: UnavailableError after the retries", async () => {
    const client = new KgApiClient({ baseUrl: "http://127.0.0.1:9", retries: 1, backoffMs: 1 });
    await assert.rejects(client.stats(), (e: unknown) =>
      e instanceof UnavailableError && e.status === undefined && /unreachable.*after 2 attempts/.test(e.message));
  });
});

describe("planner", () => {
  const task = "Put a heated apple in the fridge.";

  it("ready", async () => {
    assert.equal((await planner.ready()).status, "ready");
  });

  it("planNext from the start, then replan after a failure", async () => {
    const first = await planner.planNext({ task, mode: "planS", dataset: "alfred", policy: "kg" });
    assert.equal(first.done, false);
    assert.ok(first.subtask && first.candidates.length > 0);
    assert.ok(first.candidates.every((c) => c.dataset === "alfred"));
    const failed = first.subtask as Subtask;
    const other = await planner.replan({ task, mode: "planS", dataset: "alfred", policy: "kg",
      failed_subtask: failed, reason: "r_below_threshold" });
    assert.ok(other.subtask);
    assert.notDeepEqual([other.subtask.action, other.subtask.args], [failed.action, failed.args]);
  });

  it("422: BadInputError with fields", async () => {
    await assert.rejects(planner.planNext({ task, k: 0 }), (e: unknown) => {
      assert.ok(e instanceof BadInputError);
      assert.ok(e.fields.some((f) => f.loc.join(".") === "body.k"), JSON.stringify(e.fields));
      return true;
    });
  });
});

describe("planner without its knowledge service", () => {
  const downUrl = env("EVENTKG_DOWN_PLANNER_URL");

  it("ready: unavailable, as an answer", async () => {
    const r = await new PlannerClient({ baseUrl: downUrl }).ready();
    assert.equal(r.status, "unavailable");
    assert.match(r.checks.kg_api ?? "", /unreachable/);
  });

  it("503: UnavailableError with the planner's code and Retry-After", async () => {
    const client = new PlannerClient({ baseUrl: downUrl, retries: 1, maxBackoffMs: 50 });
    await assert.rejects(client.planNext({ task: "Put a heated apple in the fridge.", mode: "planS" }),
      (e: unknown) => {
        assert.ok(e instanceof UnavailableError);
        assert.equal(e.code, "kg_api_unavailable");
        assert.equal(e.retryAfterS, 5);
        return true;
      });
  });
});

describe("unknown routes", () => {
  it("404 in kg_api's envelope and in FastAPI's plain detail", async () => {
    const kgWrong = new KgApiClient({ baseUrl: `${env("EVENTKG_KG_API_URL")}/nope`, apiKey });
    await assert.rejects(kgWrong.stats(), (e: unknown) => e instanceof NotFoundError && e.code === "not_found");
    const plannerWrong = new PlannerClient({ baseUrl: `${env("EVENTKG_PLANNER_URL")}/nope` });
    await assert.rejects(plannerWrong.planNext({ task: "Put a heated apple in the fridge." }), (e: unknown) =>
      e instanceof NotFoundError && e.status === 404 && /Not Found/.test(e.message));
  });
});

describe("error envelopes", () => {
  it("reads kg_api's envelope and FastAPI's plain detail alike", () => {
    assert.deepEqual(parseErrorBody({ error: { code: "not_found", message: "no event" } }),
      { code: "not_found", message: "no event", fields: [] });
    assert.deepEqual(parseErrorBody({ detail: "Not Found" }), { message: "Not Found", fields: [] });
    const v = parseErrorBody({ detail: [{ loc: ["body", "k"], msg: "too small", type: "greater_than_equal" }] });
    assert.deepEqual(v.fields, [{ loc: ["body", "k"], msg: "too small", type: "greater_than_equal" }]);
  });
});
