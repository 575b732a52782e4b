// An episode on its scan's navigation graph, top-down, one panel per floor the episode touches: the
// graph's edges and viewpoints, the gold path, the agent's moves coloured by piece (walks back dashed,
// the rewind dotted), the start, the goal, the end and every backtrack. One element per move and per
// gold step, on the floor its first viewpoint is on (a move between floors is drawn there, marked).
import type { Episode, ScanView } from "./api.js";
import { h, pieceColour, s } from "./dom.js";

const PANEL = 380;
const PAD = 16;
const MARGIN_M = 3;   // around the episode's own viewpoints: the panel shows the part of the floor it used
const MIN_SPAN_M = 8;

interface Point { x: number; y: number; floor: number }

export function drawEpisode(scan: ScanView, episode: Episode): HTMLElement {
  const where = new Map<string, Point>();
  scan.viewpoints.forEach((v) => where.set(v.id, { x: v.x, y: v.y, floor: v.floor }));
  const missing = [...new Set([...episode.gold_path, ...episode.agent_path])].filter((v) => !where.has(v));
  const touched = new Set<number>();
  for (const v of [...episode.gold_path, ...episode.agent_path]) {
    const p = where.get(v);
    if (p !== undefined) touched.add(p.floor);
  }
  const panels = [...touched].sort((a, b) => a - b).map((floor) => panel(scan, episode, where, floor));
  const others = scan.floors.filter((f) => !touched.has(f.index)).map((f) => f.index);
  return h("div", { class: "nav-drawing", "data-testid": "nav-drawing" },
    h("div", { class: "panels" }, ...panels),
    others.length ? h("p", { class: "muted" }, `floors without the episode: ${others.join(", ")}`) : null,
    missing.length ? h("p", { class: "error", "data-testid": "missing-viewpoints" },
      `${missing.length} viewpoints of the episode are not in scan ${scan.scan}: ${missing.slice(0, 3).join(", ")}`) : null);
}

function panel(scan: ScanView, episode: Episode, where: Map<string, Point>, floor: number): HTMLElement {
  const mine = scan.viewpoints.filter((v) => v.floor === floor);
  const used = [...episode.gold_path, ...episode.agent_path].map((id) => where.get(id))
    .filter((p): p is Point => p !== undefined && p.floor === floor);
  const xs = used.map((v) => v.x);
  const ys = used.map((v) => v.y);
  const span = Math.max(Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys), MIN_SPAN_M) + 2 * MARGIN_M;
  const x0 = (Math.max(...xs) + Math.min(...xs) - span) / 2;
  const y0 = (Math.max(...ys) + Math.min(...ys) - span) / 2;
  const scale = (PANEL - 2 * PAD) / span;
  // North (+y) up: SVG's y grows downwards.
  const px = (p: Point) => PAD + (p.x - x0) * scale;
  const py = (p: Point) => PANEL - PAD - (p.y - y0) * scale;
  const svg = s("svg", { width: PANEL, height: PANEL, viewBox: `0 0 ${PANEL} ${PANEL}`, class: "floor",
    "data-floor": floor, "data-testid": "floor-panel" });
  const at = (id: string) => where.get(id);
  for (const [i, j] of scan.edges) {
    const a = scan.viewpoints[i];
    const b = scan.viewpoints[j];
    if (a === undefined || b === undefined || a.floor !== floor || b.floor !== floor) continue;
    svg.appendChild(s("line", { x1: px(a), y1: py(a), x2: px(b), y2: py(b), class: "edge" }));
  }
  for (const v of mine) {
    svg.appendChild(s("circle", { cx: px(v), cy: py(v), r: 2.5, class: "vp" }, s("title", {}, v.id)));
  }
  const segment = (from: string, to: string, attrs: Record<string, string | number>, title: string) => {
    const a = at(from);
    const b = at(to);
    if (a === undefined || b === undefined || a.floor !== floor) return;
    const cross = b.floor !== floor;
    svg.appendChild(s("line", { x1: px(a), y1: py(a), x2: px(b), y2: py(b), ...attrs,
      class: `${attrs.class ?? ""}${cross ? " cross-floor" : ""}` }, s("title", {}, title + (cross ? ` (to floor ${b.floor})` : ""))));
  };
  episode.gold_path.slice(1).forEach((to, k) => segment(episode.gold_path[k] ?? to, to, { class: "gold-step" },
    `gold step ${k + 1}`));
  for (const move of episode.moves) {
    const from = episode.agent_path[move.move - 1];
    if (from === undefined) continue;
    const piece = move.piece === null || move.piece === undefined ? null : episode.pieces[move.piece];
    const what = piece ? `piece ${move.piece! + 1}: ${piece.subtask}` : move.kind;
    const sr = move.r === null || move.r === undefined ? "" : `, S ${move.s} R ${move.r.toFixed(2)}`;
    segment(from, move.viewpoint, { class: `move ${move.kind}`, stroke: pieceColour(move.piece), "data-move": move.move },
      `move ${move.move} (${move.kind.replace("_", " ")}) ${what}${sr}`);
  }
  const mark = (id: string | undefined, build: (x: number, y: number) => SVGElement) => {
    const p = id === undefined ? undefined : at(id);
    if (p !== undefined && p.floor === floor) svg.appendChild(build(px(p), py(p)));
  };
  for (const bt of episode.backtracks) {
    const id = bt.at_move === null || bt.at_move === undefined ? undefined : episode.agent_path[bt.at_move];
    mark(id, (x, y) => s("path", { d: `M${x - 6},${y - 6}L${x + 6},${y + 6}M${x - 6},${y + 6}L${x + 6},${y - 6}`,
      class: "backtrack", "data-testid": "backtrack-mark" }, s("title", {}, `backtrack (${bt.reason ?? ""}) after move `
      + `${bt.at_move}: back to ${bt.returned_to}`)));
  }
  mark(episode.gold_path[episode.gold_path.length - 1], (x, y) => s("circle", { cx: x, cy: y, r: 8, class: "goal" },
    s("title", {}, "goal")));
  mark(episode.gold_path[0], (x, y) => s("rect", { x: x - 5, y: y - 5, width: 10, height: 10, class: "start" },
    s("title", {}, "start")));
  mark(episode.agent_path[episode.agent_path.length - 1], (x, y) => s("path",
    { d: `M${x},${y - 7}L${x + 6},${y + 5}L${x - 6},${y + 5}Z`, class: "end" }, s("title", {}, "where the agent ended")));
  const label = scan.floors[floor];
  return h("figure", { class: "floor-figure" }, svg,
    h("figcaption", {}, `floor ${floor}${label ? ` (level ${label.level.toFixed(1)} m, ${label.viewpoints} viewpoints)` : ""}`));
}
