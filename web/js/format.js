// Number and configuration text for the panels, and the round steps of their axes and
// scale bars. A leaf (no imports): Node loads it too (the browser tests).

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

/** A round step (1, 2 or 5 times a power of ten) near `x`. */
export function niceStep(x) {
  const p = 10 ** Math.floor(Math.log10(x));
  const f = x / p;
  return (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * p;
}

/** Millimetres for a scale bar at `scale` [px per m]: a round length between 25 and 160 px. */
export function barMm(scale) {
  for (const mm of [1, 2, 5, 10, 20, 50, 100]) if (mm * 1e-3 * scale >= 25 && mm * 1e-3 * scale <= 160) return mm;
  return 10;
}
