/** An agent loop against the live planner: plan the next subtask, act (scripted here: the second
 * subtask fails once, as when the action model's R falls below the threshold), re-plan on the
 * failure, and go on until the planner says done.
 *
 *   EVENTKG_PLANNER_URL=http://127.0.0.1:8300 npm run example
 */

import { PlannerClient, type Subtask } from "../src/index.js";

const planner = new PlannerClient({ baseUrl: process.env.EVENTKG_PLANNER_URL ?? "http://127.0.0.1:8300" });
const task = process.argv[2] ?? "Put a heated apple in the fridge.";
const base = { task, mode: "planS", dataset: "alfred", policy: "kg" } as const;

/** The scripted action model: true when the subtask succeeded. */
const act = (step: number, attempt: number) => !(step === 1 && attempt === 0);

const history: Subtask[] = [];
for (let step = 0; step < 30; step++) {
  let plan = await planner.planNext({ ...base, history });
  const failures: Subtask[] = [];
  for (let attempt = 0; plan.subtask && !act(step, attempt); attempt++) {
    console.log(`step ${step}: failed  ${plan.subtask.text}`);
    failures.push(plan.subtask);
    const [failed, ...earlier] = [...failures].reverse();
    plan = await planner.replan({ ...base, history, failed_subtask: failed!, earlier_failures: earlier,
      reason: "r_below_threshold" });
    console.log(`step ${step}: replanned -> ${plan.subtask?.text ?? "(done)"}`);
  }
  if (plan.done || !plan.subtask) {
    console.log(`done after ${history.length} subtasks`);
    process.exit(0);
  }
  console.log(`step ${step}: done    ${plan.subtask.text} [${plan.subtask.action} ${plan.subtask.args?.join(", ")}]`);
  history.push(plan.subtask);
}
console.log("no end after 30 steps");
process.exit(1);
