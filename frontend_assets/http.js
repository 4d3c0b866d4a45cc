// JSON over HTTP for the pages (trainer, label): one helper, one error shape.
// A non-2xx answer throws an Error whose message names the request and the server's reason,
// with the HTTP status in `err.status`.

export async function api(method, path, body) {
  const opts = { method, headers: {} };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(path, opts);
  const text = await r.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (_) { data = text; }
  if (!r.ok) {
    const detail = data && typeof data === "object" ? data.detail || data.error || JSON.stringify(data) : data;
    const err = new Error(`${method} ${path}: ${r.status} ${typeof detail === "string" ? detail : JSON.stringify(detail)}`);
    err.status = r.status;
    throw err;
  }
  return data;
}
