// REST client of the studio (docs/api.md). Every error becomes an ApiError with the server's
// message; the pages show it. When the server answers 401 (ILPO_STUDIO_TOKEN is set), the
// token is asked once, kept in localStorage and sent as a Bearer token on every POST/DELETE.
import { promptModal } from "./ui.js";

const TOKEN_KEY = "ilpoStudioToken";
const MUTATING = new Set(["POST", "PUT", "PATCH", "DELETE"]);

export class ApiError extends Error {
  constructor(status, detail, path) {
    super(describe(status, detail, path));
    this.name = "ApiError";
    this.status = status;
    this.detail = detail;
    this.path = path;
  }

  /** 422 details as [{path: "remap.steps", loc: [...], msg}] (loc without "body"). */
  get fieldErrors() {
    if (this.status !== 422 || !Array.isArray(this.detail)) return [];
    return this.detail.map((d) => {
      const loc = (d.loc || []).filter((p, i) => !(i === 0 && (p === "body" || p === "query")));
      return { loc, path: loc.join("."), msg: cleanMsg(d.msg) };
    });
  }
}

function cleanMsg(msg) {
  return String(msg || "invalid").replace(/^Value error, /, "");
}

function describe(status, detail, path) {
  if (status === 0) return `the server is unreachable (${detail})`;
  if (Array.isArray(detail)) {
    return detail
      .map((d) => {
        const loc = (d.loc || []).filter((p) => p !== "body").join(".");
        return loc ? `${loc}: ${cleanMsg(d.msg)}` : cleanMsg(d.msg);
      })
      .join("; ");
  }
  if (typeof detail === "string" && detail) return detail;
  return `HTTP ${status} on ${path}`;
}

export function getToken() {
  try {
    return localStorage.getItem(TOKEN_KEY) || null;
  } catch {
    return null;
  }
}

export function setToken(token) {
  try {
    if (token) localStorage.setItem(TOKEN_KEY, token);
    else localStorage.removeItem(TOKEN_KEY);
  } catch {
    /* private mode: keep it for this page only */
  }
  memoryToken = token || null;
  document.dispatchEvent(new CustomEvent("studio-token", { detail: { present: !!token } }));
}

let memoryToken = null;
let tokenPrompt = null;

async function askToken(wrong) {
  if (!tokenPrompt) {
    tokenPrompt = promptModal({
      title: "This studio needs its token",
      text: wrong
        ? "The token was refused. Enter the value of ILPO_STUDIO_TOKEN the server was started with."
        : "The server was started with ILPO_STUDIO_TOKEN: starting, cancelling and deleting need it. It is kept in this browser (localStorage).",
      label: "Token",
      type: "password",
      submit: "Save token",
    }).then((value) => {
      tokenPrompt = null;
      if (value) setToken(value.trim());
      return value ? value.trim() : null;
    });
  }
  return tokenPrompt;
}

export function url(path, query) {
  const params = new URLSearchParams();
  for (const [k, v] of Object.entries(query || {})) {
    if (v === undefined || v === null || v === "") continue;
    params.set(k, Array.isArray(v) ? v.join(",") : String(v));
  }
  const qs = params.toString();
  return qs ? `${path}?${qs}` : path;
}

/** fetch + JSON + errors. opts: {query, body (JSON), raw (Blob/File body), signal}. */
export async function request(method, path, opts = {}) {
  const headers = {};
  let body;
  if (opts.raw !== undefined) {
    body = opts.raw;
    headers["Content-Type"] = "application/octet-stream";
  } else if (opts.body !== undefined) {
    body = JSON.stringify(opts.body);
    headers["Content-Type"] = "application/json";
  }
  const token = getToken() || memoryToken;
  if (MUTATING.has(method) && token) headers.Authorization = `Bearer ${token}`;
  const target = url(path, opts.query);
  let resp;
  try {
    resp = await fetch(target, { method, headers, body, signal: opts.signal, cache: "no-store" });
  } catch (err) {
    if (err.name === "AbortError") throw err;
    throw new ApiError(0, err.message || "network error", target);
  }
  if (resp.status === 401 && MUTATING.has(method) && !opts._retried) {
    const given = await askToken(!!token);
    if (given) return request(method, path, { ...opts, _retried: true });
  }
  if (resp.status === 204) return null;
  const type = resp.headers.get("content-type") || "";
  let data = null;
  if (type.includes("json")) {
    try {
      data = await resp.json();
    } catch {
      data = null;
    }
  } else {
    data = await resp.text();
  }
  if (!resp.ok) {
    const detail = data && typeof data === "object" ? data.detail : data;
    throw new ApiError(resp.status, detail, target);
  }
  return data;
}

export const api = {
  get: (path, query, opts = {}) => request("GET", path, { ...opts, query }),
  post: (path, body, query) => request("POST", path, { body, query }),
  upload: (path, file, query) => request("POST", path, { raw: file, query }),
  del: (path) => request("DELETE", path),

  health: () => api.get("/api/health"),
  envs: () => cached("envs", () => api.get("/api/envs")),
  experts: () => cached("experts", () => api.get("/api/experts")),
  runSchema: () => cached("schema-run", () => api.get("/api/schema/run")),
  analysisSchema: () => cached("schema-analysis", () => api.get("/api/schema/analysis")),
  datasets: () => api.get("/api/datasets"),

  runs: (query) => api.get("/api/runs", query),
  run: (id) => api.get(`/api/runs/${id}`),
  submitRun: (config, name) => api.post("/api/runs", config, { name }),
  labelRun: (id, body) => request("PATCH", `/api/runs/${id}`, { body }),
  validateRun: (config) => api.post("/api/runs/validate", config),
  cancelRun: (id) => api.post(`/api/runs/${id}/cancel`),
  deleteRun: (id) => api.del(`/api/runs/${id}`),
  seriesInfo: (id) => api.get(`/api/runs/${id}/metrics/keys`),
  /** {keys, after, before, max_points} */
  metrics: (id, query, opts) => api.get(`/api/runs/${id}/metrics`, query, opts),
  logs: (id, query, kind = "runs") => api.get(`/api/${kind}/${id}/logs`, query),
  artifacts: (id) => api.get(`/api/runs/${id}/artifacts`),

  analyses: (query) => api.get("/api/analyses", query),
  analysis: (id) => api.get(`/api/analyses/${id}`),
  submitAnalysis: (body) => api.post("/api/analyses", body),
  cancelAnalysis: (id) => api.post(`/api/analyses/${id}/cancel`),
  deleteAnalysis: (id) => api.del(`/api/analyses/${id}`),
  analysisResult: (id) => api.get(`/api/analyses/${id}/result`),
  /** Measured ILPO-MP return against k (shipped table), {env, expert} filter. */
  returnVsK: (query) =>
    cached(`return-vs-k:${JSON.stringify(query)}`, () => api.get("/api/analyses/return-vs-k", query)),
};

const cache = new Map();
function cached(key, fn) {
  if (!cache.has(key)) {
    const p = fn().catch((err) => {
      cache.delete(key);
      throw err;
    });
    cache.set(key, p);
  }
  return cache.get(key);
}
