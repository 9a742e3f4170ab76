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

/** A size in bytes as "0 kB", "119.0 kB" or "2.34 MB" (1 kB = 1000 B); "-" when not a number. */
export function bytesText(n) {
  if (typeof n !== "number" || !Number.isFinite(n) || n < 0) return "-";
  if (n < 1e6) return `${(n / 1e3).toFixed(n === 0 ? 0 : 1)} kB`;
  return `${(n / 1e6).toFixed(n < 1e8 ? 2 : 1)} MB`;
}

/** A duration in seconds as m:ss ("0:07", "12:03", "75:00"; whole seconds, rounded down). */
export function durationText(s) {
  if (typeof s !== "number" || !Number.isFinite(s) || s < 0) return "-:--";
  const t = Math.floor(s);
  return `${Math.floor(t / 60)}:${String(t % 60).padStart(2, "0")}`;
}
