// S and R along an episode's moves: R after each own move (a line per piece, in the piece's colour),
// S = 1 as a square at the top, the walks back shaded, a backtrack as a red line.
import type { Episode } from "./api.js";
import { pieceColour, s } from "./dom.js";

const W = 560;
const H = 170;
const L = 34;
const R = 10;
const T = 12;
const B = 26;

export function plotSignals(episode: Episode): SVGSVGElement {
  const n = Math.max(episode.moves.length, 1);
  const x = (move: number) => L + ((move - 0.5) / n) * (W - L - R);
  const y = (value: number) => T + (1 - value) * (H - T - B);
  const svg = s("svg", { width: W, height: H, viewBox: `0 0 ${W} ${H}`, class: "signals", "data-testid": "signals-plot" });
  for (const v of [0, 0.25, 0.5, 0.75, 1]) {
    svg.appendChild(s("line", { x1: L, x2: W - R, y1: y(v), y2: y(v), class: v === 0 || v === 1 ? "axis" : "grid" }));
    svg.appendChild(s("text", { x: L - 4, y: y(v) + 4, "text-anchor": "end", class: "tick" }, v.toFixed(2)));
  }
  const step = (W - L - R) / n;
  for (const move of episode.moves) {
    if (move.kind !== "own") {
      svg.appendChild(s("rect", { x: x(move.move) - step / 2, y: T, width: step, height: H - T - B,
        class: `shade ${move.kind}` }, s("title", {}, `move ${move.move}: ${move.kind.replace("_", " ")}`)));
    }
  }
  for (const bt of episode.backtracks) {
    if (bt.at_move === null || bt.at_move === undefined) continue;
    const bx = x(bt.at_move) + step / 2;
    svg.appendChild(s("line", { x1: bx, x2: bx, y1: T, y2: H - B, class: "bt-line" },
      s("title", {}, `backtrack after move ${bt.at_move} (${bt.reason ?? ""})`)));
  }
  const byPiece = new Map<number, [number, number][]>();
  for (const move of episode.moves) {
    if (move.r === null || move.r === undefined || move.piece === null || move.piece === undefined) continue;
    const points = byPiece.get(move.piece) ?? [];
    points.push([x(move.move), y(move.r)]);
    byPiece.set(move.piece, points);
  }
  for (const [piece, points] of byPiece) {
    svg.appendChild(s("polyline", { points: points.map(([a, b]) => `${a},${b}`).join(" "), class: "r-line",
      stroke: pieceColour(piece) }));
  }
  for (const move of episode.moves) {
    if (move.r !== null && move.r !== undefined) {
      svg.appendChild(s("circle", { cx: x(move.move), cy: y(move.r), r: 3.5, class: "r-point",
        fill: pieceColour(move.piece) }, s("title", {}, `move ${move.move}: R ${move.r.toFixed(3)}, S ${move.s}`)));
    }
    if (move.s === 1) {
      svg.appendChild(s("rect", { x: x(move.move) - 4, y: T - 4, width: 8, height: 8, class: "s-point" },
        s("title", {}, `move ${move.move}: S = 1 (subtask done)`)));
    }
    if (n <= 40 || move.move % 5 === 0) {
      svg.appendChild(s("text", { x: x(move.move), y: H - B + 14, "text-anchor": "middle", class: "tick" },
        String(move.move)));
    }
  }
  svg.appendChild(s("text", { x: W - R, y: H - 2, "text-anchor": "end", class: "tick" }, "move"));
  svg.appendChild(s("text", { x: 2, y: T - 2, class: "tick" }, "R"));
  return svg;
}
