// A plans file (`eval plan --plans`): every goal-only plan against its gold one, filterable by exact or
// not, task type and scene; a chosen plan side by side with the gold one, its first divergence marked.
import type { OpenedFile, PlanRecord } from "./api.js";
import { clear, esc, filterable, h, rowList } from "./dom.js";

type Step = string[] | null;

function stepText(step: Step | undefined): string {
  if (step === undefined) return "";
  if (step === null || step.length === 0) return "(no subgoal)";
  return `${step[0]}(${step.slice(1).join(", ")})`;
}

function showPlan(plan: PlanRecord, host: HTMLElement): void {
  const length = Math.max(plan.gold.length, plan.predicted.length);
  const rows = Array.from({ length }, (_, i) => {
    const mark = plan.divergence === i ? "divergence" : plan.divergence !== null && plan.divergence !== undefined
      && i > plan.divergence ? "after" : "same";
    return h("tr", { class: mark, "data-testid": mark === "divergence" ? "divergence" : "plan-row" },
      h("td", {}, String(i)), h("td", {}, stepText(plan.gold[i])), h("td", {}, stepText(plan.predicted[i])));
  });
  const frame = (f: Record<string, unknown> | null | undefined) =>
    f ? Object.entries(f).filter(([, v]) => v !== null && v !== false && v !== "").map(([k, v]) => `${k} ${String(v)}`)
      .join(", ") : "–";
  clear(host, h("h3", {}, plan.text),
    h("p", { class: "muted" }, `${plan.uid} · ${plan.task_type ?? "?"} · ${plan.scene ?? "?"} · `
      + (plan.exact ? "exact" : `first divergence at step ${plan.divergence} (${plan.divergence_kind})`)),
    h("p", { class: "muted" }, `read by the planner: ${frame(plan.frame)}`),
    h("p", { class: "muted" }, `ALFRED's reading: ${frame(plan.gold_frame)}`),
    h("table", { class: "plan-vs-gold", "data-testid": "plan-vs-gold" }, h("thead", {}, h("tr", {}, h("th", {}, "step"),
      h("th", {}, "gold"), h("th", {}, "plan"))), h("tbody", {}, ...rows)));
}

export function showPlans(opened: OpenedFile, out: HTMLElement): void {
  const plans = opened.plans;
  const exact = plans.filter((p) => p.exact).length;
  const types = [...new Set(plans.map((p) => p.task_type ?? "?"))].sort();
  const scenes = [...new Set(plans.map((p) => p.scene ?? "?"))].sort();
  const option = (v: string, text: string) => h("option", { value: v }, text);
  const outcome = h("select", { "data-testid": "filter-exact", "aria-label": "exact" }, option("", "exact or not"),
    option("exact", "exact"), option("failed", "failed"));
  const type = h("select", { "data-testid": "filter-type", "aria-label": "task type" },
    option("", `every task type (${types.length})`), ...types.map((t) => option(t, t)));
  const scene = h("select", { "data-testid": "filter-scene", "aria-label": "scene" },
    option("", `every scene (${scenes.length})`), ...scenes.map((t) => option(t, t)));
  const shown = h("span", { "data-testid": "shown-count" });
  const table = rowList("plans-table", "plan-record", "180px 200px 170px 100px 56px 160px",
    ["uid", "goal", "task type", "scene", "exact", "first divergence"], plans.map((p) => ({
      cls: p.exact ? "ok" : "fail", cells: [esc(p.uid), esc(p.text), esc(p.task_type ?? "?"), esc(p.scene ?? "?"),
        p.exact ? "✓" : "✗", p.exact ? "" : `step ${p.divergence}: ${esc(p.divergence_kind ?? "")}`] })));
  const detail = h("div", { class: "episode-detail", "data-testid": "plan-detail" });
  const keep = (p: PlanRecord) => (outcome.value === "" || (outcome.value === "exact") === p.exact)
    && (type.value === "" || (p.task_type ?? "?") === type.value) && (scene.value === "" || (p.scene ?? "?") === scene.value);
  const apply = filterable(table, plans.length, [outcome, type, scene], shown, (i) => keep(plans[i]!),
    (i) => showPlan(plans[i]!, detail));
  clear(out, h("p", { "data-testid": "plans-summary" }, `${opened.name}: ${plans.length} plans, ${exact} exact `
    + `(${(100 * exact / Math.max(plans.length, 1)).toFixed(2)}%)`),
  h("div", { class: "filters" }, outcome, type, scene, shown),
  h("div", { class: "split" }, table, detail));
  apply();
}
