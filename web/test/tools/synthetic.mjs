// Deterministic synthetic inputs shared by the web tests and benchmarks: a random generator,
// random networks in the tensor order of docs/format.md §7.1, and a wavy grid mesh.

/** xorshift32 generator of numbers uniform in [-1, 1). */
export function rng(seed) {
  let s = seed >>> 0 || 1;
  return () => { s ^= s << 13; s >>>= 0; s ^= s >>> 17; s ^= s << 5; s >>>= 0; return s / 2 ** 31 - 1; };
}

/**
 * Tensors (Float32Array[], §7.1 order) of a random network: Q frequencies, l layers of width k, g
 * ring layers; a fraction zeroFraction of every weight matrix is 0, the rest scaled to keep the
 * pre-activations of order 1; LayerNorm gains near 1, offsets and biases near 0.
 */
export function randomNetwork(Q, l, k, g, zeroFraction, seed) {
  const r = rng(seed);
  const mat = (out, inp) => Float32Array.from({ length: out * inp },
    () => (Math.abs(r()) < zeroFraction ? 0 : r() / Math.sqrt(inp * (1 - zeroFraction))));
  const vec = (n, base) => Float32Array.from({ length: n }, () => base + 0.3 * r());
  const T = [];
  for (let i = 0; i < l; i++) T.push(mat(k, i ? k : 6 * Q), vec(k, 0));
  for (let i = 0; i < l; i++) T.push(vec(k, 1), vec(k, 0));
  for (let j = 0; j < g; j++) T.push(mat(k, j ? k : 6 * Q), vec(k, 0));
  for (let j = 0; j + 1 < g; j++) T.push(vec(k, 1), vec(k, 0));
  T.push(mat(3, k), vec(3, 0));
  return T;
}

/** n x n vertices of a wavy sheet over [-0.4, 0.4]^2, squares split along a diagonal. */
export function wavySheet(n) {
  const p = new Float64Array(3 * n * n);
  for (let i = 0; i < n; i++) {
    for (let j = 0; j < n; j++) {
      const x = -0.4 + 0.8 * i / (n - 1), y = -0.4 + 0.8 * j / (n - 1);
      p.set([x, y, 0.1 * Math.sin(7 * x) * Math.cos(5 * y)], 3 * (i * n + j));
    }
  }
  const faces = new Uint32Array(6 * (n - 1) * (n - 1));
  let q = 0;
  for (let i = 0; i + 1 < n; i++) {
    for (let j = 0; j + 1 < n; j++) {
      const a = i * n + j;
      faces.set([a, a + n, a + n + 1, a, a + n + 1, a + 1], q);
      q += 6;
    }
  }
  return { p, faces };
}
