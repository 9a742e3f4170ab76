// Small DOM helpers.

/** The element with this id. */
export const $ = (id) => document.getElementById(id);

/** Set `el`'s text to `t`, touching the DOM only when it changes. */
export function setText(el, t) {
  if (el.textContent !== t) el.textContent = t;
}

/** Set `el`'s attribute `k` to `v`, touching the DOM only when it changes. */
export function setAttr(el, k, v) {
  if (el.getAttribute(k) !== v) el.setAttribute(k, v);
}

/** Set `el`'s data-`key` (dataset name) to `v`, touching the DOM only when it changes. */
export function setData(el, key, v) {
  if (el.dataset[key] !== v) el.dataset[key] = v;
}

/** `x` as text safe inside markup (an element's text or a quoted attribute). */
export const esc = (x) => String(x).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
