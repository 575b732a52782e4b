// The page: three views behind tabs (#/ask, #/plan, #/episodes) and concept pages (#/concept/<dataset>/<key>),
// under the services' state banner.
import { mountAsk, showConcept } from "./ask.js";
import type { Dataset } from "./api.js";
import { byId } from "./dom.js";
import { mountEpisodes } from "./episodes.js";
import { mountPlan } from "./plan.js";
import { watchServices } from "./status.js";

const VIEWS = ["ask", "plan", "episodes", "concept"] as const;
type View = (typeof VIEWS)[number];

function route(): void {
  const [, name = "ask", ...rest] = window.location.hash.split("/");
  const view: View = (VIEWS as readonly string[]).includes(name) ? (name as View) : "ask";
  for (const v of VIEWS) {
    byId(`view-${v}`).hidden = v !== view;
    document.querySelector(`nav a[data-view="${v}"]`)?.classList.toggle("active", v === view);
  }
  if (view === "concept") {
    const [dataset = "alfred", key = ""] = rest;
    void showConcept(dataset as Dataset, decodeURIComponent(key), byId("concept-result"));
  }
}

mountAsk();
mountPlan();
mountEpisodes();
watchServices();
window.addEventListener("hashchange", route);
route();
