// rpdstore editor: the one script, and nothing depends on it. It moves the "new
// device" marker on the top view while the add-sensor form is filled in (the
// Preview button draws the same on the server when scripts are off), saves the
// form being edited on Ctrl+S / Cmd+S / Ctrl+Enter (its primary button), and
// zooms the top view on Ctrl+wheel (the zoom links do the same without it).
"use strict";
(function () {
  const NS = "http://www.w3.org/2000/svg";
  function num(form, name) {
    const v = parseFloat(form.elements[name].value);
    return Number.isFinite(v) ? v : 0;
  }
  // A 3D pose composed as in MRPT's CPose3D (R = Rz(yaw) Ry(pitch) Rx(roll)).
  function rot(yaw, pitch, roll) {
    const d = Math.PI / 180, cy = Math.cos(yaw * d), sy = Math.sin(yaw * d);
    const cp = Math.cos(pitch * d), sp = Math.sin(pitch * d), cr = Math.cos(roll * d), sr = Math.sin(roll * d);
    return [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr]];
  }
  function place(svg, form) {
    const base = form.elements.base.value;
    let x = num(form, "x"), y = num(form, "y"), z = num(form, "z");
    let R = rot(num(form, "yaw"), num(form, "pitch"), num(form, "roll"));
    if (base !== "") {
      const g = svg.querySelector('g.device[data-id="' + CSS.escape(base) + '"]');
      if (g) {
        // The base's heading in the plane; its full pose is drawn by the server's preview.
        const by = parseFloat(g.dataset.yaw), Rb = rot(by, 0, 0);
        const bx = parseFloat(g.dataset.x), byy = parseFloat(g.dataset.y);
        const nx = bx + Rb[0][0] * x + Rb[0][1] * y, ny = byy + Rb[1][0] * x + Rb[1][1] * y;
        x = nx; y = ny;
        const M = [[0, 0, 0], [0, 0, 0], [0, 0, 0]];
        for (let i = 0; i < 3; i++) for (let j = 0; j < 3; j++) for (let k = 0; k < 3; k++) M[i][j] += Rb[i][k] * R[k][j];
        R = M;
      }
    }
    const hx = R[0][0], hy = R[1][0];
    return { x: x, y: y, heading: Math.atan2(hy, hx) };
  }
  function update(svg, form) {
    const x0 = parseFloat(svg.dataset.x0), y1 = parseFloat(svg.dataset.y1), s = parseFloat(svg.dataset.scale);
    const p = place(svg, form);
    let g = svg.querySelector("g.preview");
    if (!g) {
      g = document.createElementNS(NS, "g");
      g.setAttribute("class", "device preview");
      g.setAttribute("data-id", "new");
      const c = document.createElementNS(NS, "circle");
      c.setAttribute("r", "7"); c.setAttribute("fill", "none"); c.setAttribute("stroke", "#f79009");
      c.setAttribute("stroke-width", "2"); c.setAttribute("stroke-dasharray", "4 3");
      const l = document.createElementNS(NS, "line");
      l.setAttribute("stroke", "#f79009"); l.setAttribute("stroke-width", "2");
      const t = document.createElementNS(NS, "text");
      t.setAttribute("font-size", "11"); t.setAttribute("font-family", "sans-serif");
      g.append(c, l, t);
      svg.append(g);
    }
    const cx = (p.x - x0) * s, cy = (y1 - p.y) * s;
    const c = g.querySelector("circle"), l = g.querySelector("line"), t = g.querySelector("text");
    c.setAttribute("cx", cx.toFixed(1)); c.setAttribute("cy", cy.toFixed(1));
    l.setAttribute("x1", cx.toFixed(1)); l.setAttribute("y1", cy.toFixed(1));
    l.setAttribute("x2", (cx + 22 * Math.cos(p.heading)).toFixed(1));
    l.setAttribute("y2", (cy - 22 * Math.sin(p.heading)).toFixed(1));
    t.setAttribute("x", (cx + 9).toFixed(1)); t.setAttribute("y", (cy - 9).toFixed(1));
    t.textContent = "new " + (form.elements.type.value || "device");
    g.dataset.x = String(p.x); g.dataset.y = String(p.y);
  }
  // The button a save shortcut presses: the primary ("save") button of the form
  // that has focus; none outside a form, or in a form with no primary button
  // (copy, rename, remove, revert are never a keystroke away), nor in a form marked
  // data-no-shortcut (the confirm page of a removal or a revert, a login that sends
  // such a form again), whatever its buttons.
  function saveButton(target) {
    const form = target && target.closest ? target.closest("form") : null;
    if (!form || form.closest("[data-no-shortcut]")) return null;
    const button = form.querySelector("button.primary[type=submit], button.primary:not([type])");
    return button && !button.disabled ? button : null;
  }
  function onKey(e) {
    const save = (e.key === "s" || e.key === "S") && (e.ctrlKey || e.metaKey) && !e.altKey && !e.shiftKey;
    const enter = e.key === "Enter" && (e.ctrlKey || e.metaKey) && !e.altKey;
    if (!save && !enter) return;
    const button = saveButton(document.activeElement);
    if (!button) return;  // the browser's own Ctrl+S (save the page) outside a form
    e.preventDefault();
    if (e.repeat) return;
    // requestSubmit runs the form's own validation and sends the button's name=value
    // (action=save), as a click would.
    button.form.requestSubmit(button);
  }
  document.addEventListener("keydown", onKey);
  // A link to a form field (the error banner's "Go to the field") focuses the field
  // too, not only scrolls to it.
  document.addEventListener("click", function (e) {
    const a = e.target.closest ? e.target.closest('a[href^="#"]') : null;
    if (!a) return;
    const el = document.getElementById(decodeURIComponent(a.hash.slice(1)));
    if (el && el.matches("input, select, textarea")) el.focus();
  });
  document.addEventListener("DOMContentLoaded", function () {
    // Say so on the buttons the shortcut presses (read out by screen readers, shown on hover).
    for (const b of document.querySelectorAll("form button.primary")) {
      if (b.closest("[data-no-shortcut]")) continue;
      b.setAttribute("aria-keyshortcuts", "Control+S Meta+S Control+Enter");
      if (!b.title) b.title = "Ctrl+S or Ctrl+Enter in the form";
    }
  });
  document.addEventListener("DOMContentLoaded", function () {
    const svg = document.getElementById("topview"), form = document.getElementById("sensor-form");
    if (!svg || !form) return;
    form.addEventListener("input", function () { update(svg, form); });
    form.addEventListener("change", function () { update(svg, form); });
  });
})();
// Top view: Ctrl+wheel (or a pinch) over the picture zooms in or out round the pointer
// by following the page's own zoom links (?zoom=&cx=&cy=); without this script those
// links under the picture do the same.
(function () {
  document.addEventListener("DOMContentLoaded", function () {
    const svg = document.getElementById("topview"), link = document.querySelector("nav.topview-zoom a");
    if (!svg || !link) return;
    let timer = null, steps = 0, at = null;
    function go() {
      const zoom = Math.min(64, Math.max(1, parseFloat(svg.dataset.zoom || "1") * Math.pow(2, steps)));
      const url = new URL(link.href);
      url.search = "";
      if (zoom > 1) {
        url.searchParams.set("zoom", String(zoom));
        url.searchParams.set("cx", at[0].toPrecision(4));
        url.searchParams.set("cy", at[1].toPrecision(4));
      }
      window.location.assign(url.toString());
    }
    svg.addEventListener("wheel", function (e) {
      if (!e.ctrlKey && !e.metaKey) return;  // a plain wheel scrolls the page
      e.preventDefault();
      steps += e.deltaY < 0 ? 1 : -1;
      const r = svg.getBoundingClientRect(), vb = svg.viewBox.baseVal;
      const px = (e.clientX - r.left) * vb.width / r.width, py = (e.clientY - r.top) * vb.height / r.height;
      const s = parseFloat(svg.dataset.scale);
      at = [parseFloat(svg.dataset.x0) + px / s, parseFloat(svg.dataset.y1) - py / s];
      clearTimeout(timer);
      timer = setTimeout(go, 200);
    }, { passive: false });
  });
})();
