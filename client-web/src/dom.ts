// Small DOM helpers: elements by id, and elements built with text from data (never as HTML).
export const byId = <T extends HTMLElement = HTMLElement>(id: string): T => document.getElementById(id) as T;

export const checked = (id: string): boolean => byId<HTMLInputElement>(id).checked;

export const numberIn = (id: string): number => Number(byId<HTMLInputElement>(id).value);

export function element<K extends keyof HTMLElementTagNameMap>(tag: K, text = "", className = ""): HTMLElementTagNameMap[K] {
  const el = document.createElement(tag);
  el.textContent = text;
  if (className) el.className = className;
  return el;
}

export function option(value: string, text = value): HTMLOptionElement {
  const o = element("option", text);
  o.value = value;
  return o;
}

export function link(href: string, text: string): HTMLAnchorElement {
  const a = element("a", text);
  a.href = href;
  return a;
}

// A button inside a clickable row: its click does not reach the row.
export function button(label: string, onClick: () => void): HTMLButtonElement {
  const b = element("button", label);
  b.addEventListener("click", (e) => {
    e.stopPropagation();
    onClick();
  });
  return b;
}
