// The services' state banner: "knowledge service unavailable" while kg_api does not answer (likewise the
// planner), cleared by itself once it does. Asked every poll_s seconds while a service is down, less
// often while both are up, and at once after any 503 the page gets.
import { api, ApiError, onUnavailable, type StatusResponse } from "./api.js";
import { byId, clear, h } from "./dom.js";

const WHILE_UP_S = 20;
let timer: number | undefined;
let pollS = 3;

function render(status: StatusResponse | null, webDown: ApiError | null): boolean {
  const banner = byId("service-banner");
  const notes: HTMLElement[] = [];
  if (webDown !== null) {
    notes.push(h("div", { class: "banner down", "data-testid": "web-unavailable" }, webDown.message));
  } else if (status !== null) {
    if (!status.kg_api.ok) {
      notes.push(h("div", { class: "banner down", "data-testid": "kg-unavailable", title: status.kg_api.detail },
        `knowledge service unavailable (${status.kg_api.url}): retrying every ${status.poll_s} s`));
    }
    if (!status.planner.ok) {
      notes.push(h("div", { class: "banner down", "data-testid": "planner-unavailable", title: status.planner.detail },
        `planner unavailable (${status.planner.url}): retrying every ${status.poll_s} s`));
    }
  }
  clear(banner, ...notes);
  document.body.dataset.kgApi = status?.kg_api.ok ? "ok" : "unavailable";
  return notes.length > 0;
}

export async function checkServices(): Promise<void> {
  window.clearTimeout(timer);
  let down: boolean;
  try {
    const status = await api.status();
    pollS = status.poll_s;
    down = render(status, null);
  } catch (error) {
    down = render(null, error instanceof ApiError ? error : new ApiError(0, "web_unreachable", String(error)));
  }
  timer = window.setTimeout(() => void checkServices(), 1000 * (down ? pollS : WHILE_UP_S));
}

export function watchServices(): void {
  onUnavailable(() => void checkServices());
  void checkServices();
}
