// Starts Swagger UI for /docs (service/routes/docs.py). A served file, not an inline script,
// so the page's Content-Security-Policy can forbid inline scripts. Every URL is relative to
// the page, so the docs also work behind a proxy that mounts the service under a prefix.
"use strict";

const KEY_STORAGE = "imutwin.api_key";  // shared with the dashboard (same origin, same tab)

function storedKey() {
  try { return sessionStorage.getItem(KEY_STORAGE) || ""; } catch (e) { return ""; }
}

window.addEventListener("DOMContentLoaded", () => {
  const input = document.getElementById("api-key");
  input.value = storedKey();
  input.addEventListener("change", () => {
    try { sessionStorage.setItem(KEY_STORAGE, input.value.trim()); } catch (e) { /* storage off */ }
  });
  document.getElementById("api-key-form").addEventListener("submit", (ev) => ev.preventDefault());
  window.ui = SwaggerUIBundle({
    url: "openapi.json",
    dom_id: "#swagger-ui",
    presets: [SwaggerUIBundle.presets.apis, SwaggerUIBundle.SwaggerUIStandalonePreset],
    layout: "BaseLayout",
    deepLinking: true,
    validatorUrl: null,  // never ask a validator service elsewhere
    requestInterceptor: (req) => {
      const key = storedKey();
      if (key) req.headers.Authorization = "Bearer " + key;
      return req;
    },
  });
});
