// Ask the graph: a subtask (POST /v1/retrieve) or a task (POST /v1/retrieve/start); the top-k similar
// events with their scores and provenance, and what followed them (NEXT counts), drawn as a small
// layered graph. Clicking a successor retrieves again with its text and adds what followed it.
import { api, ApiError, type Dataset, type EventRef, type Mode, type Query } from "./api.js";
import { byId, clear, fmt, h, s, shorten, showError } from "./dom.js";

type NodeKind = "query" | "hit" | "task" | "successor";

interface GraphNode {
  key: string;
  text: string;
  kind: NodeKind;
  depth: number;
  row: number;
  event?: EventRef;
  score?: number;
  expanded: boolean;
}

interface GraphEdge {
  from: string;
  to: string;
  label: string;
  kind: "similar" | "next" | "first";
}

const COLUMN = 270;
const ROW = 46;
const NODE_W = 220;
const NODE_H = 32;

class KnowledgeGraph {
  nodes = new Map<string, GraphNode>();
  edges: GraphEdge[] = [];
  private rows: number[] = [];

  add(key: string, text: string, kind: NodeKind, depth: number, extra: Partial<GraphNode> = {}): GraphNode {
    const found = this.nodes.get(key);
    if (found !== undefined) return found;
    const row = this.rows[depth] ?? 0;
    this.rows[depth] = row + 1;
    const node: GraphNode = { key, text, kind, depth, row, expanded: false, ...extra };
    this.nodes.set(key, node);
    return node;
  }

  link(from: string, to: string, label: string, kind: GraphEdge["kind"]): void {
    if (!this.edges.some((e) => e.from === from && e.to === to)) this.edges.push({ from, to, label, kind });
  }

  /** A hit and its successors (NEXT counts), below `parent`. */
  addHit(parent: GraphNode, event: EventRef, score: number, successors: { event: EventRef; count: number }[],
    kind: NodeKind = "hit"): void {
    const hit = this.add(event.uid, event.text, kind, parent.depth + 1, { event, score, expanded: true });
    hit.expanded = true;
    this.link(parent.key, hit.key, `sim ${fmt(score)}`, "similar");
    this.addSuccessors(hit, successors);
  }

  addSuccessors(from: GraphNode, successors: { event: EventRef; count: number }[]): void {
    for (const next of successors) {
      const node = this.add(next.event.uid, next.event.text, "successor", from.depth + 1, { event: next.event });
      this.link(from.key, node.key, `NEXT ${next.count}`, "next");
    }
    from.expanded = true;
  }
}

function nodeBox(node: GraphNode): { x: number; y: number } {
  return { x: 10 + node.depth * COLUMN, y: 10 + node.row * ROW };
}

function draw(graph: KnowledgeGraph, host: HTMLElement, expand: (node: GraphNode) => void): void {
  const nodes = [...graph.nodes.values()];
  const width = 20 + (Math.max(...nodes.map((n) => n.depth)) + 1) * COLUMN;
  const height = 20 + Math.max(...nodes.map((n) => n.row + 1)) * ROW;
  const svg = s("svg", { width, height, viewBox: `0 0 ${width} ${height}`, class: "kg-graph", "data-testid": "kg-graph" });
  for (const edge of graph.edges) {
    const a = graph.nodes.get(edge.from);
    const b = graph.nodes.get(edge.to);
    if (a === undefined || b === undefined) continue;
    const p = nodeBox(a);
    const q = nodeBox(b);
    const x1 = p.x + NODE_W;
    const y1 = p.y + NODE_H / 2;
    const x2 = q.x;
    const y2 = q.y + NODE_H / 2;
    const mid = (x1 + x2) / 2;
    svg.appendChild(s("path", { d: `M${x1},${y1} C${mid},${y1} ${mid},${y2} ${x2},${y2}`, class: `edge ${edge.kind}`,
      "data-from": edge.from, "data-to": edge.to, "data-label": edge.label }));
    svg.appendChild(s("text", { x: x2 - 4, y: y2 - 5, class: "edge-label", "text-anchor": "end" }, edge.label));
  }
  for (const node of nodes) {
    const { x, y } = nodeBox(node);
    const canExpand = node.kind === "successor" && !node.expanded;
    const g = s("g", { class: `node ${node.kind}${canExpand ? " expandable" : ""}`, transform: `translate(${x},${y})`,
      "data-kind": node.kind, "data-uid": node.event?.uid ?? "", "data-testid": `node-${node.kind}` },
    s("title", {}, node.text + (node.event ? `\n${node.event.uid} (${node.event.dataset})` : "")),
    s("rect", { width: NODE_W, height: NODE_H, rx: 6 }),
    s("text", { x: 8, y: 20 }, shorten(node.text, 34)));
    if (canExpand) g.addEventListener("click", () => expand(node));
    svg.appendChild(g);
  }
  clear(host, svg);
}

function provenance(event: EventRef): string {
  const subgoal = event.action ? ` · ${event.action}(${(event.args ?? []).join(", ")})` : "";
  return `${event.dataset} · ${event.uid}${subgoal}`;
}

async function showEvent(uid: string, host: HTMLElement): Promise<void> {
  clear(host, h("p", { class: "muted" }, "reading the event…"));
  try {
    const found = await api.event(uid);
    const e = found.event;
    const concept = e.concept
      ? h("a", { href: `#/concept/${e.dataset}/${encodeURIComponent(e.concept)}`, "data-testid": "concept-link" },
        e.concept)
      : "none";
    clear(host, h("div", { class: "event-detail", "data-testid": "event-detail" },
      h("h3", {}, e.text),
      h("p", {}, `${provenance(e)} · in ${e.frequency} task steps · normalised "${e.norm}" · concept `, concept),
      h("p", {}, `followed by: ${found.successors.map((t) => `${shorten(t.event.text, 40)} (${t.count})`).join("; ") || "nothing"}`),
      h("p", {}, `preceded by: ${found.predecessors.map((t) => `${shorten(t.event.text, 40)} (${t.count})`).join("; ") || "nothing"}`)));
  } catch (error) {
    showError(host, error instanceof ApiError ? error.message : String(error));
  }
}

function hitsTable(rows: { rank: number; event: EventRef; score: number; next: string }[], detail: HTMLElement):
  HTMLTableElement {
  const body = h("tbody");
  for (const row of rows) {
    const text = h("a", { href: "#/ask", class: "event-link" }, row.event.text);
    text.addEventListener("click", (ev) => {
      ev.preventDefault();
      void showEvent(row.event.uid, detail);
    });
    body.appendChild(h("tr", { "data-testid": "hit-row", "data-uid": row.event.uid },
      h("td", {}, String(row.rank)), h("td", {}, fmt(row.score, 3)), h("td", {}, text),
      h("td", { class: "muted" }, provenance(row.event)), h("td", {}, row.next)));
  }
  return h("table", { class: "hits", "data-testid": "hits-table" },
    h("thead", {}, h("tr", {}, h("th", {}, "#"), h("th", {}, "score"), h("th", {}, "subtask"),
      h("th", {}, "provenance"), h("th", {}, "followed by (NEXT count)"))), body);
}

function readForm(): Query & { kind: "subtask" | "task" } {
  const value = (id: string) => byId<HTMLInputElement | HTMLSelectElement>(id).value;
  return { text: value("ask-text").trim(), kind: value("ask-kind") as "subtask" | "task",
    dataset: value("ask-dataset") as Dataset, mode: value("ask-mode") as Mode, k: Number(value("ask-k")) || 5 };
}

export function mountAsk(): void {
  const form = byId<HTMLFormElement>("ask-form");
  const out = byId("ask-result");
  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    void ask(readForm(), out);
  });
}

async function ask(query: Query & { kind: "subtask" | "task" }, out: HTMLElement): Promise<void> {
  if (!query.text) {
    showError(out, "type a subtask or a task first");
    return;
  }
  clear(out, h("p", { class: "muted" }, "asking the knowledge service…"));
  const graph = new KnowledgeGraph();
  const root = graph.add("query", query.text, "query", 0);
  const drawing = h("div", { class: "graph-host" });
  const detail = h("div", { class: "detail-host" });
  let rows: { rank: number; event: EventRef; score: number; next: string }[] = [];
  const redraw = () => draw(graph, drawing, (node) => void expand(node));
  const expand = async (node: GraphNode) => {
    try {
      const found = await api.retrieve({ ...query, text: node.text });
      const same = found.hits.find((hit) => hit.event.uid === node.event?.uid);
      if (same !== undefined) {
        graph.addSuccessors(node, same.successors);
      } else if (found.hits[0] !== undefined) {
        graph.addHit(node, found.hits[0].event, found.hits[0].score, found.hits[0].successors);
      }
      node.expanded = true;
      redraw();
    } catch (error) {
      showError(detail, error instanceof ApiError ? error.message : String(error));
    }
  };
  try {
    if (query.kind === "task") {
      const found = await api.retrieveStart(query);
      found.hits.forEach((hit, i) => {
        const task = graph.add(hit.task.uid, hit.task.text, "task", 1, { score: hit.score });
        graph.link(root.key, task.key, `sim ${fmt(hit.score)}`, "similar");
        if (hit.first) {
          const first = graph.add(hit.first.event.uid, hit.first.event.text, "successor", 2, { event: hit.first.event });
          graph.link(task.key, first.key, "first", "first");
          rows.push({ rank: i + 1, event: hit.first.event, score: hit.score, next: `first subtask of ${hit.task.uid}` });
        }
      });
    } else {
      const found = await api.retrieve(query);
      found.hits.forEach((hit) => graph.addHit(root, hit.event, hit.score, hit.successors));
      rows = found.hits.map((hit, i) => ({ rank: i + 1, event: hit.event, score: hit.score,
        next: hit.successors.map((t) => `${shorten(t.event.text, 30)} (${t.count})`).join("; ") || "nothing" }));
    }
  } catch (error) {
    showError(out, error instanceof ApiError ? error.message : String(error));
    return;
  }
  if (graph.nodes.size === 1) {
    clear(out, h("p", { "data-testid": "no-hits" }, "the graph holds nothing similar"));
    return;
  }
  redraw();
  clear(out, h("p", { class: "muted" }, "Click a successor (dashed) to retrieve what followed it; click a subtask in the "
    + "table for its provenance and concept."), drawing, hitsTable(rows, detail), detail);
}

export async function showConcept(dataset: Dataset, key: string, host: HTMLElement): Promise<void> {
  clear(host, h("p", { class: "muted" }, `reading concept ${key}…`));
  try {
    const found = await api.conceptNext(key, dataset);
    const body = h("tbody");
    for (const t of found.successors) {
      body.appendChild(h("tr", { "data-testid": "concept-successor" },
        h("td", {}, h("a", { href: `#/concept/${dataset}/${encodeURIComponent(t.concept.key)}` }, t.concept.key)),
        h("td", {}, String(t.count)), h("td", {}, fmt(t.probability, 3))));
    }
    clear(host, h("div", { "data-testid": "concept-view" },
      h("h2", {}, `Concept: ${found.concept.key}`),
      h("p", { class: "muted" }, `${found.concept.dataset} · ${found.concept.n_events ?? "?"} events · `
        + `${found.out_count} NEXT out of it`),
      h("table", { class: "hits" }, h("thead", {}, h("tr", {}, h("th", {}, "followed by"), h("th", {}, "count"),
        h("th", {}, "probability"))), body)));
  } catch (error) {
    showError(host, error instanceof ApiError ? error.message : String(error));
  }
}
