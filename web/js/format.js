// Number and configuration text for the panels.

/**
 * x with d decimals, "-" when it is not a finite number. A value that rounds to zero is
 * "0.000", never "-0.000" (-0 and -1e-12 alike).
 */
export function fmt(x, d) {
  if (typeof x !== "number" || !Number.isFinite(x)) return "-";
  const s = x.toFixed(d);
  return Number(s) === 0 ? (0).toFixed(d) : s;
}

/** A q from fields.js (`{kappa: [kx, ky], eps, spatial}`) as text. */
export function qs(q) {
  if (!q) return "-";
  const k = q.spatial ? `[${fmt(q.kappa[0], 1)}, ${fmt(q.kappa[1], 1)}]` : fmt(q.kappa[0], 1);
  return `kappa ${k} 1/m, eps ${fmt(q.eps, 4)}`;
}
