// Small DOM and SVG helpers: elements are built with attributes and children in one call.

type Child = Node | string | null | undefined | false;
type Attrs = Record<string, string | number | boolean | undefined>;

function set(node: Element, attrs: Attrs): void {
  for (const [name, value] of Object.entries(attrs)) {
    if (value === undefined || value === false) continue;
    node.setAttribute(name, value === true ? "" : String(value));
  }
}

function append(node: Node, children: Child[]): void {
  for (const child of children) {
    if (child === null || child === undefined || child === false) continue;
    node.appendChild(typeof child === "string" ? document.createTextNode(child) : child);
  }
}

export function h<K extends keyof HTMLElementTagNameMap>(tag: K, attrs: Attrs = {}, ...children: Child[]):
  HTMLElementTagNameMap[K] {
  const node = document.createElement(tag);
  set(node, attrs);
  append(node, children);
  return node;
}

const SVG_NS = "http://www.w3.org/2000/svg";

export function s<K extends keyof SVGElementTagNameMap>(tag: K, attrs: Attrs = {}, ...children: Child[]):
  SVGElementTagNameMap[K] {
  const node = document.createElementNS(SVG_NS, tag);
  set(node, attrs);
  append(node, children);
  return node;
}

export function byId<T extends HTMLElement>(id: string): T {
  const node = document.getElementById(id);
  if (node === null) throw new Error(`the page has no #${id}`);
  return node as T;
}

export function clear(node: Node, ...children: Child[]): void {
  while (node.firstChild) node.removeChild(node.firstChild);
  append(node, children);
}

/** Escapes text for the one place the page writes HTML as a string: the long episode tables. */
export function esc(text: string): string {
  return text.replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
}

export function fmt(value: number | null | undefined, digits = 2): string {
  return value === null || value === undefined ? "–" : value.toFixed(digits);
}

export function shorten(text: string, most: number): string {
  return text.length <= most ? text : `${text.slice(0, most - 1)}…`;
}

/** Colours of the pieces (subtasks) of an episode, in order; they repeat after ten. */
export const PIECE_COLOURS = ["#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22",
  "#7f7f7f", "#aec7e8", "#ffbb78"];

export function pieceColour(index: number | null | undefined): string {
  return index === null || index === undefined ? "#555" : PIECE_COLOURS[index % PIECE_COLOURS.length] ?? "#555";
}

/** A message box in `host`: an error the page shows instead of a blank view. */
export function showError(host: HTMLElement, message: string): void {
  clear(host, h("div", { class: "error", role: "alert", "data-testid": "error" }, message));
}

export interface ListRow {
  cells: string[];   // HTML, escaped by the caller
  cls: string;
}

/** A long list as rows of cells on a CSS grid (`columns`, its template). Rows off screen are not laid
 * out (content-visibility: auto), so 1,000 of them draw about as fast as a screenful; a table of as
 * many took a second of layout. */
export function rowList(testid: string, rowTestid: string, columns: string, head: string[], rows: ListRow[]):
  HTMLElement {
  const list = h("div", { class: "list", "data-testid": testid, style: `--columns: ${columns}` });
  const line = (cells: string[], attrs: string) => `<div ${attrs}>${cells.map((c) => `<span>${c}</span>`).join("")}</div>`;
  list.innerHTML = line(head.map(esc), 'class="row head"')
    + rows.map((r, i) => line(r.cells, `class="row ${r.cls}" data-i="${i}" data-testid="${rowTestid}"`)).join("");
  return list;
}

/** A list's rows shown by `keep(i)` (the i-th record), re-applied on each control's change, with
 * "showing n of N" in `shown`; a click on a row selects it and calls `choose(i)`. */
export function filterable(list: HTMLElement, total: number, controls: HTMLElement[], shown: HTMLElement,
  keep: (i: number) => boolean, choose: (i: number) => void): () => void {
  const rows = Array.from(list.querySelectorAll<HTMLElement>(".row[data-i]"));
  const apply = () => {
    let n = 0;
    for (const row of rows) {
      const show = keep(Number(row.dataset.i));
      if (row.hidden === show) row.hidden = !show;   // only rows that change: a style pass each
      n += Number(show);
    }
    shown.textContent = `showing ${n} of ${total}`;
  };
  controls.forEach((control) => control.addEventListener("change", apply));
  list.addEventListener("click", (ev) => {
    const row = (ev.target as HTMLElement).closest<HTMLElement>(".row[data-i]");
    if (row === null) return;
    list.querySelector(".row.selected")?.classList.remove("selected");
    row.classList.add("selected");
    choose(Number(row.dataset.i));
  });
  return apply;
}
