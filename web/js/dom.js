// Small DOM helpers.

/** The element with this id. */
export const $ = (id) => document.getElementById(id);

/** Set `el`'s text to `t`, touching the DOM only when it changes. */
export function setText(el, t) {
  if (el.textContent !== t) el.textContent = t;
}
