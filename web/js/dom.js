// Small DOM helpers.

/** The element with this id. */
export const $ = (id) => document.getElementById(id);
