// Number and configuration text for the panels.

/** x with d decimals, "-" when it is not a finite number. */
export function fmt(x, d) {
  return typeof x === "number" && Number.isFinite(x) ? x.toFixed(d) : "-";
}

/** A q from fields.js (`{kappa: [kx, ky], eps, spatial}`) as text. */
export function qs(q) {
  if (!q) return "-";
  const k = q.spatial ? `[${fmt(q.kappa[0], 1)}, ${fmt(q.kappa[1], 1)}]` : fmt(q.kappa[0], 1);
  return `kappa ${k} 1/m, eps ${fmt(q.eps, 4)}`;
}
