// A goal's plan from the planner, step by step (POST /v1/plan), each step with the knowledge (L, the
// retrieved candidates) it was planned with.
import { api, ApiError, type Dataset, type Schemas } from "./api.js";
import { byId, clear, fmt, h, showError } from "./dom.js";

type Subtask = Schemas["Subtask"];

function subgoal(subtask: Subtask): string {
  return subtask.action ? `${subtask.action}(${(subtask.args ?? []).join(", ")})` : "";
}

function same(a: Schemas["Candidate"], b: Subtask): boolean {
  return a.text === b.text || (!!a.action && a.action === b.action && (a.args ?? []).join() === (b.args ?? []).join());
}

function stepView(step: Schemas["PlanRunStep"]): HTMLElement {
  const chosen = step.subtask;
  const title = chosen === null
    ? h("span", { class: "done" }, "done: the planner ends the plan here")
    : h("span", {}, h("b", {}, subgoal(chosen) || chosen.text), subgoal(chosen) ? ` — ${chosen.text}` : "");
  const rows = step.candidates.map((c) => h("tr", { class: chosen && same(c, chosen) ? "chosen" : "" },
    h("td", {}, c.action ? `${c.action}(${(c.args ?? []).join(", ")})` : ""), h("td", {}, c.text),
    h("td", {}, fmt(c.score, 3)), h("td", {}, String(c.count)), h("td", { class: "muted" }, c.via),
    h("td", {}, fmt(c.similarity, 3)), h("td", {}, c.dataset)));
  const knowledge = step.candidates.length === 0
    ? h("p", { class: "muted" }, "no knowledge retrieved (planD, or nothing similar)")
    : h("table", { class: "hits candidates" }, h("thead", {}, h("tr", {}, h("th", {}, "subgoal"), h("th", {}, "text"),
      h("th", {}, "score"), h("th", {}, "count"), h("th", {}, "via (most similar retrieved)"), h("th", {}, "similarity"),
      h("th", {}, "dataset"))), h("tbody", {}, ...rows));
  return h("li", { class: "plan-step", "data-testid": "plan-step" },
    h("details", {}, h("summary", {}, title, h("span", { class: "muted" },
      ` · ${step.policy}${step.fallback ? ` (fallback: ${step.fallback_reason ?? ""})` : ""} · `
      + `${step.candidates.length} candidates · ${fmt(step.latency_ms, 1)} ms`)), knowledge));
}

export function mountPlan(): void {
  const form = byId<HTMLFormElement>("plan-form");
  const out = byId("plan-result");
  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    const value = (id: string) => byId<HTMLInputElement | HTMLSelectElement>(id).value;
    const task = value("plan-task").trim();
    if (!task) {
      showError(out, "type a goal first");
      return;
    }
    const policy = value("plan-policy");
    void run({ task, dataset: value("plan-dataset") as Dataset, mode: value("plan-mode") as Schemas["PlanMode"],
      k: Number(value("plan-k")) || 5, ...(policy ? { policy: policy as Schemas["PolicyName"] } : {}) }, out);
  });
}

async function run(body: Schemas["PlanRunRequest"], out: HTMLElement): Promise<void> {
  clear(out, h("p", { class: "muted" }, "planning, one step at a time…"));
  try {
    const plan = await api.plan(body);
    const grounding = plan.grounding
      ? h("p", { class: "muted", "data-testid": "grounding" }, "the goal as read: " + Object.entries(plan.grounding)
        .filter(([, v]) => v !== null && v !== false).map(([k, v]) => `${k} ${String(v)}`).join(", "))
      : null;
    clear(out, h("p", {}, `${plan.steps.length} planner answers, ${plan.done ? "ended by the planner" : "stopped at the "
      + "step limit"} (${plan.mode}, ${plan.dataset})`), grounding,
    h("ol", { class: "plan", "data-testid": "plan" }, ...plan.steps.map(stepView)));
  } catch (error) {
    showError(out, error instanceof ApiError ? error.message : String(error));
  }
}
