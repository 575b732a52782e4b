// Episodes: a file of `eval nav --episodes` or `--trajectories` (or `eval plan --plans`, plansview.ts),
// read by the web app (POST /v1/files) and shown as a filterable list; an episode chosen from it is
// drawn on its scan's graph with its pieces, S and R, and backtracks.
import { api, ApiError, type Episode, type OpenedFile, type ScanView } from "./api.js";
import { byId, clear, esc, filterable, fmt, h, pieceColour, rowList, showError } from "./dom.js";
import { drawEpisode } from "./navgraph.js";
import { showPlans } from "./plansview.js";
import { plotSignals } from "./plot.js";

const scans = new Map<string, Promise<ScanView>>();

function scanOf(id: string): Promise<ScanView> {
  let found = scans.get(id);
  if (found === undefined) {
    found = api.scan(id);
    found.catch(() => scans.delete(id));
    scans.set(id, found);
  }
  return found;
}

export function mountEpisodes(): void {
  const input = byId<HTMLInputElement>("file-input");
  const again = byId<HTMLButtonElement>("file-reopen");
  const open = () => {
    const file = input.files?.[0];
    if (file !== undefined) void openFile(file);
  };
  input.addEventListener("change", open);
  again.addEventListener("click", open);
}

async function openFile(file: File): Promise<void> {
  // How long opening took, and where (the web app's check, reading the file here, drawing the list): kept on
  // the body for whoever measures the page (the browser test prints it).
  const started = performance.now();
  const errors = byId("file-error");
  const out = byId("episodes-result");
  clear(errors);
  clear(out, h("p", { class: "muted" }, `reading ${file.name}…`));
  const value = (id: string) => byId<HTMLInputElement | HTMLSelectElement>(id).value.trim();
  let opened: OpenedFile;
  let read = started;
  let answered = started;
  try {
    opened = await api.openFile(file, value("file-dataset"), value("file-split"));
    answered = performance.now();
    if (opened.episodes === null) {
      // An episodes file, checked by the web app: its records are the file's own.
      opened.episodes = JSON.parse(await file.text()) as Episode[];
    }
    read = performance.now();
  } catch (error) {
    clear(out);
    showError(errors, error instanceof ApiError ? error.message : `${file.name}: ${String(error)}`);
    return;
  }
  if (opened.kind === "plans") {
    showPlans(opened, out);
  } else {
    showEpisodes(opened, out);
  }
  // The list laid out, as the next frame will show it.
  void out.getBoundingClientRect();
  const done = performance.now();
  document.body.dataset.openedMs = (done - started).toFixed(0);
  document.body.dataset.openedPhases = `web app ${(answered - started).toFixed(0)} ms, read ${(read - answered).toFixed(0)} `
    + `ms, list ${(done - read).toFixed(0)} ms`;
}

interface Filters { outcome: string; backtracks: string; scan: string }

function keep(episode: Episode, f: Filters): boolean {
  const success = episode.metrics.sr >= 1;
  if (f.outcome === "success" && !success) return false;
  if (f.outcome === "failure" && success) return false;
  if (f.backtracks === "with" && episode.backtracks.length === 0) return false;
  if (f.backtracks === "without" && episode.backtracks.length > 0) return false;
  return !(f.scan && episode.scan !== f.scan);
}

function select(id: string, label: string, options: [string, string][]): HTMLSelectElement {
  return h("select", { id, "aria-label": label, "data-testid": id },
    ...options.map(([v, text]) => h("option", { value: v }, text)));
}

function showEpisodes(opened: OpenedFile, out: HTMLElement): void {
  const episodes = opened.episodes ?? [];
  const successes = episodes.filter((e) => e.metrics.sr >= 1).length;
  const backtracked = episodes.filter((e) => e.backtracks.length > 0).length;
  const outcome = select("filter-outcome", "outcome", [["", "success and failure"], ["success", "success"],
    ["failure", "failure"]]);
  const backtracks = select("filter-backtracks", "backtracks", [["", "backtracked or not"], ["with", "backtracked"],
    ["without", "never backtracked"]]);
  const scan = select("filter-scan", "scan", [["", `every scan (${opened.scans.length})`],
    ...opened.scans.map((s): [string, string] => [s, s])]);
  const shown = h("span", { "data-testid": "shown-count" });
  const rows = episodes.map((e) => ({ cls: e.metrics.sr >= 1 ? "ok" : "fail", cells: [esc(e.instr_id), esc(e.scan),
    e.metrics.sr >= 1 ? "✓" : "✗", fmt(e.metrics.ne), fmt(e.metrics.tl), String(e.pieces.length),
    String(e.backtracks.length), String(e.agent_path.length - 1)] }));
  const table = rowList("episodes-table", "episode-row", "104px 120px 44px 64px 64px 72px 100px 72px",
    ["instr_id", "scan", "SR", "NE", "TL", "pieces", "backtracks", "moves"], rows);
  const detail = h("div", { class: "episode-detail", "data-testid": "episode-detail" });
  const apply = filterable(table, episodes.length, [outcome, backtracks, scan], shown,
    (i) => keep(episodes[i]!, { outcome: outcome.value, backtracks: backtracks.value, scan: scan.value }),
    (i) => void showEpisode(episodes[i]!, detail));
  const source = opened.kind === "trajectories" ? ` (trajectories, against ${opened.dataset} ${opened.split})` : "";
  clear(out, h("p", { "data-testid": "episodes-summary" }, `${opened.name}${source}: ${episodes.length} episodes, `
    + `SR ${(100 * successes / Math.max(episodes.length, 1)).toFixed(1)}%, ${backtracked} backtracked`),
  h("div", { class: "filters" }, outcome, backtracks, scan, shown),
  h("div", { class: "split" }, table, detail));
  apply();
}

function piecesView(episode: Episode): HTMLElement {
  if (episode.pieces.length === 0) {
    return h("p", { class: "muted" }, "a trajectories file holds no pieces: the path alone is drawn");
  }
  return h("ol", { class: "pieces", "data-testid": "pieces" }, ...episode.pieces.map((p) => {
    const moves = p.first_move === null || p.first_move === undefined ? "no move"
      : p.first_move === p.last_move ? `move ${p.first_move}` : `moves ${p.first_move}–${p.last_move}`;
    const back = p.walked_back ? `, walked back ${p.walked_back}` : "";
    return h("li", { "data-testid": "piece", style: `border-left-color: ${pieceColour(p.index)}` },
      h("span", { class: "chip", style: `background: ${pieceColour(p.index)}` }, String(p.index + 1)),
      ` ${p.subtask} `, h("span", { class: `outcome ${p.outcome}` }, p.outcome + (p.reason ? ` (${p.reason})` : "")),
      h("span", { class: "muted" }, ` · ${moves}${back}${p.replan ? " · re-planned" : ""}`
        + `${p.done_in_place ? " · S = 1 in place" : ""}`));
  }));
}

async function showEpisode(episode: Episode, host: HTMLElement): Promise<void> {
  const m = episode.metrics;
  const head = h("div", {},
    h("h3", {}, `${episode.instr_id} · ${episode.scan} · ${m.sr >= 1 ? "success" : "failure"}`),
    h("p", { class: "instruction", "data-testid": "instruction" }, episode.instruction),
    h("p", { class: "muted" }, `TL ${fmt(m.tl)} m · NE ${fmt(m.ne)} m · SPL ${fmt(m.spl)} · OSR ${fmt(m.osr, 0)} · `
      + `stopped by ${episode.stopped_by} · ${episode.backtracks.length} backtracks`
      + `${episode.rewound ? ` · rewound ${episode.rewound} moves` : ""}`),
    piecesView(episode));
  clear(host, head, h("p", { class: "muted" }, `drawing scan ${episode.scan}…`));
  try {
    const scan = await scanOf(episode.scan);
    clear(host, head, legend(), drawEpisode(scan, episode),
      h("h4", {}, "S and R along the moves"), plotSignals(episode));
  } catch (error) {
    clear(host, head);
    showError(host, error instanceof ApiError ? error.message : String(error));
  }
}

function legend(): HTMLElement {
  const item = (cls: string, text: string) => h("span", { class: `legend-item ${cls}` }, text);
  return h("p", { class: "legend" }, item("gold", "gold path"), item("own", "agent's moves (colour: piece)"),
    item("walk-back", "walked back"), item("bt", "✕ backtrack"), item("start", "■ start"), item("goal", "◯ goal"),
    item("end", "▲ end"));
}
