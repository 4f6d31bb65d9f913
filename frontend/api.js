// @ts-check
/** HTTP client of the imulab API: JSON in and out, errors as Error(detail). */

const TOKEN_KEY = "imulab_token";

/**
 * Access token (only needed when the server sets IMULAB_TOKEN): taken from ?token= once, then
 * kept in this tab's sessionStorage and in a SameSite=Strict cookie, and removed from the address
 * bar, so it never appears in a request URL (access logs, history, Referer). fetch sends it as
 * an Authorization header; links, EventSource and the 3D view's page and websocket carry the
 * cookie.
 * @returns {string}
 */
function takeToken() {
  const params = new URLSearchParams(location.search);
  const fromUrl = params.get("token");
  if (fromUrl) {
    sessionStorage.setItem(TOKEN_KEY, fromUrl);
    params.delete("token");
    const query = params.toString();
    history.replaceState(null, "", location.pathname + (query ? `?${query}` : "") + location.hash);
  }
  const value = fromUrl || sessionStorage.getItem(TOKEN_KEY) || "";
  if (value) document.cookie = `${TOKEN_KEY}=${encodeURIComponent(value)}; path=/; SameSite=Strict`;
  return value;
}

export const token = takeToken();

/**
 * An API URL (for fetch, links and EventSource; the token travels in a header or the cookie).
 * @param {string} path path under /api/v1, e.g. "/datasets"
 * @param {Record<string, string | number | undefined | null>} [query]
 * @returns {string}
 */
export function apiUrl(path, query = {}) {
  const u = new URL(`/api/v1${path}`, location.origin);
  for (const [k, v] of Object.entries(query)) {
    if (v !== undefined && v !== null && v !== "") u.searchParams.set(k, String(v));
  }
  return u.pathname + u.search;
}

/**
 * Call the API; resolves to the parsed JSON, rejects with the server's detail message.
 * @param {string} path
 * @param {{method?: string, query?: Record<string, any>, json?: any, body?: BodyInit, signal?: AbortSignal}} [opts]
 * @returns {Promise<any>}
 */
export async function api(path, opts = {}) {
  /** @type {Record<string, string>} */
  const headers = {};
  if (token) headers.Authorization = `Bearer ${token}`;
  let body = opts.body;
  if (opts.json !== undefined) {
    headers["Content-Type"] = "application/json";
    body = JSON.stringify(opts.json);
  }
  const res = await fetch(apiUrl(path, opts.query), {
    method: opts.method || (body ? "POST" : "GET"),
    headers,
    body,
    signal: opts.signal,
  });
  if (res.status === 204) return null;
  const text = await res.text();
  let data = null;
  try {
    data = text ? JSON.parse(text) : null;
  } catch {
    data = null;
  }
  if (!res.ok) {
    const detail = data && data.detail ? data.detail : text.slice(0, 200) || res.statusText;
    throw new Error(String(detail));
  }
  return data;
}
