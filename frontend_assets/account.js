// Who is signed in, for every page: `GET /api/auth/me` once, the name and role in `#who`, and the
// sign-out button `#btn-signout` (shown when sign-in is on; it clears the cookie and reloads, which
// shows the sign-in form).

import { api } from "./http.js";

/** The signed-in user ({name, role, auth}); retried until the server answers (the page was served). */
export async function whoAmI() {
  for (let wait = 500; ; wait = Math.min(wait * 2, 5000)) {
    try {
      return await api("GET", "/api/auth/me");
    } catch (e) {
      if (e.status === 401) return null;  // signed out meanwhile: nobody
      await new Promise((r) => setTimeout(r, wait));
    }
  }
}

/** Show `me` in `#who` and wire `#btn-signout`. */
export function showAccount(me) {
  const who = document.getElementById("who");
  const btn = document.getElementById("btn-signout");
  if (who) who.textContent = !me ? "" : me.auth === "on" ? `signed in as ${me.name} (${me.role})` : "local (sign-in off)";
  if (!btn) return;
  btn.hidden = !me || me.auth !== "on";
  if (btn.dataset.wired) return;
  btn.dataset.wired = "1";
  btn.addEventListener("click", async () => {
    try { await api("POST", "/api/auth/logout"); } finally { location.reload(); }
  });
}
