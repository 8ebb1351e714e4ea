// Decodes .nmc bytes off the page's main thread, so that the page keeps reading the stream and
// answering the mouse while a level decodes. Messages: {id, bytes, opts} -> {id, result} or
// {id, error: {name, message}}; the result's typed arrays are transferred, and `ms` is the time
// of decode() itself.

import { decode } from '../src/index.js';
import { dracoModule } from '../src/draco.js';

// Load the Draco decoder (wasm) at once, so that the first decode time is the decode's own.
const ready = dracoModule().catch(() => null);

self.onmessage = async (e) => {
  const { id, bytes, opts } = e.data;
  try {
    await ready;
    const t0 = performance.now();
    const result = await decode(bytes, opts);
    const ms = performance.now() - t0;
    self.postMessage({ id, result, ms }, [result.positions.buffer, result.faces.buffer]);
  } catch (err) {
    self.postMessage({ id, error: { name: err?.name ?? 'Error', message: err?.message ?? String(err) } });
  }
};
