// irujax view: the map of one intersection on its BEV intensity image (plain SVG, no library).
// The data is the JSON in <script id="irujax-data">, written by irujax/view.py. Map
// coordinates are the sensor frame in metres; the drawing plane is (u, v) = (-y, -x), so
// that x (forward) points up and y (left) to the left, as in bev.png.
(function () {
  "use strict";
  var SVG_NS = "http://www.w3.org/2000/svg";
  var data = JSON.parse(document.getElementById("irujax-data").textContent);
  var svg = document.getElementById("bev");
  var viewport = document.getElementById("viewport");
  var tooltip = document.getElementById("tooltip");
  var grid = data.grid;
  var classById = {};
  data.classes.forEach(function (c) { classById[c.id] = c; });

  function el(tag, attrs, parent) {
    var e = document.createElementNS(SVG_NS, tag);
    for (var k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }
  function h(tag, attrs, text, parent) {
    var e = document.createElement(tag);
    for (var k in attrs) e.setAttribute(k, attrs[k]);
    if (text !== undefined && text !== null) e.textContent = text;
    if (parent) parent.appendChild(e);
    return e;
  }
  function fmt(v, digits) {
    if (v === null || v === undefined) return "-";
    if (typeof v === "number") {
      if (digits !== undefined) return v.toFixed(digits);
      return Number.isInteger(v) ? String(v) : v.toFixed(3);
    }
    return String(v);
  }
  function pathData(pts, closed) {
    var s = "M" + (-pts[1]) + " " + (-pts[0]);
    for (var k = 2; k < pts.length; k += 2) s += "L" + (-pts[k + 1]) + " " + (-pts[k]);
    return closed ? s + "Z" : s;
  }

  // ---- layers -------------------------------------------------------------------------
  // Every drawn element is an item: {layer, rec, path}; layer 0 is the map, k > 0 the
  // references. items[layer][i] is element i of that layer.
  var layers = [];
  function buildLayer(group, elements, kind, index) {
    var byClass = {};
    var halos = el("g", {"class": "halos"}, group);
    data.classes.forEach(function (c) {
      byClass[c.id] = el("g", {"class": "cls cls-" + c.name, "data-cls": c.name,
                               stroke: c.color, fill: c.color}, group);
    });
    var items = elements.map(function (rec) {
      var p = el("path", {"class": "el" + (rec.poly ? " poly" : ""), d: pathData(rec.pts, rec.poly),
                          "data-i": rec.i, "data-id": rec.id, "data-cls": classById[rec.cls].name,
                          "data-layer": index}, byClass[rec.cls]);
      return {layer: index, rec: rec, path: p};
    });
    var layer = {group: group, halos: halos, items: items, kind: kind, index: index, byClass: byClass};
    layers.push(layer);
    return layer;
  }
  var mapLayer = buildLayer(document.getElementById("map-layer"), data.elements, "map", 0);
  var refRoot = document.getElementById("references");
  data.references.forEach(function (ref, k) {
    var g = el("g", {"class": "ref ref-" + ref.kind, id: "ref-" + k}, refRoot);
    var layer = buildLayer(g, ref.elements, ref.kind, k + 1);
    layer.ref = ref;
    layer.status = {map: {}, ref: {}};  // element index -> change
    ref.changes.forEach(function (c) {
      var color = data.kind_colors[c.kind];
      if (c.ref !== null && c.ref !== undefined) {
        layer.status.ref[c.ref] = c;
        var r = ref.elements[c.ref];
        el("path", {"class": "halo", d: pathData(r.pts, r.poly), stroke: color,
                    "data-kind": c.kind, "data-side": "ref"}, layer.halos);
      }
      if (c.map !== null && c.map !== undefined) {
        layer.status.map[c.map] = c;
        var m = data.elements[c.map];
        el("path", {"class": "halo", d: pathData(m.pts, m.poly), stroke: color,
                    "data-kind": c.kind, "data-side": "map"}, layer.halos);
      }
    });
  });

  // ---- base image and rings -----------------------------------------------------------
  var base = document.getElementById("base");
  var W = grid.ny * grid.cell, H = grid.nx * grid.cell;
  var u0 = -(grid.y_min + W), v0 = -(grid.x_min + H);
  if (data.images.bev) {
    base.setAttribute("href", data.images.bev);
    base.setAttribute("x", u0); base.setAttribute("y", v0);
    base.setAttribute("width", W); base.setAttribute("height", H);
  } else {
    base.remove();
    base = null;
  }
  var rings = document.getElementById("rings");
  var ringLabels = [];
  data.rings_m.forEach(function (r) {
    el("circle", {cx: 0, cy: 0, r: r}, rings);
    var t = el("text", {x: 0, y: -r}, rings);
    t.textContent = r + " m";
    ringLabels.push({t: t, r: r});
  });

  // ---- pan and zoom -------------------------------------------------------------------
  // view: screen = s * (u, v) + (tx, ty). While the user drags or zooms, only a CSS transform
  // of the whole <svg> follows (the compositor moves the drawn picture: no repaint, however
  // many elements); 150 ms after the last step the view is committed to the SVG viewport
  // and drawn sharp again.
  var panel = document.getElementById("bev-panel");
  var view = {s: 1, tx: 0, ty: 0};
  var drawn = {s: 1, tx: 0, ty: 0};  // the view the SVG viewport holds
  var pending = false, commitTimer = null;
  function commit() {
    pending = false;
    clearTimeout(commitTimer);
    commitTimer = null;
    drawn = {s: view.s, tx: view.tx, ty: view.ty};
    viewport.setAttribute("transform", "matrix(" + view.s + " 0 0 " + view.s + " " + view.tx + " " + view.ty + ")");
    svg.style.transform = "";
    var size = 11 / view.s;
    ringLabels.forEach(function (l) {
      l.t.setAttribute("font-size", size);
      l.t.setAttribute("x", 3 / view.s);
      l.t.setAttribute("y", -l.r - 3 / view.s);
    });
  }
  function apply() {
    pending = false;
    var k = view.s / drawn.s;
    svg.style.transform = "matrix(" + k + ",0,0," + k + "," + (view.tx - k * drawn.tx) + "," + (view.ty - k * drawn.ty) + ")";
    clearTimeout(commitTimer);
    commitTimer = setTimeout(commit, 150);
  }
  function schedule() { if (!pending) { pending = true; requestAnimationFrame(apply); } }
  function fit() {
    var b = panel.getBoundingClientRect();
    var s = Math.min(b.width / W, b.height / H) * 0.98;
    view.s = s > 0 ? s : 1;
    view.tx = b.width / 2 - view.s * (u0 + W / 2);
    view.ty = b.height / 2 - view.s * (v0 + H / 2);
    commit();
  }
  function zoomAt(factor, sx, sy) {
    var s = Math.min(Math.max(view.s * factor, 0.05), 2000);
    factor = s / view.s;
    view.tx = sx - factor * (sx - view.tx);
    view.ty = sy - factor * (sy - view.ty);
    view.s = s;
    schedule();
  }
  function local(evt) {
    var b = panel.getBoundingClientRect();
    return [evt.clientX - b.left, evt.clientY - b.top];
  }
  function toMap(sx, sy) {  // panel pixels -> sensor (x, y)
    var u = (sx - view.tx) / view.s, v = (sy - view.ty) / view.s;
    return [-v, -u];
  }
  panel.addEventListener("wheel", function (evt) {
    evt.preventDefault();
    var p = local(evt);
    zoomAt(Math.exp(-evt.deltaY * (evt.deltaMode === 1 ? 0.05 : 0.0015)), p[0], p[1]);
  }, {passive: false});
  var drag = null;
  panel.addEventListener("pointerdown", function (evt) {
    if (evt.button !== 0 || evt.target.closest("button")) return;
    var p = local(evt);
    drag = {x: p[0], y: p[1], tx: view.tx, ty: view.ty, moved: false};
    panel.setPointerCapture(evt.pointerId);
  });
  panel.addEventListener("pointermove", function (evt) {
    var p = local(evt);
    if (drag) {
      var dx = p[0] - drag.x, dy = p[1] - drag.y;
      if (!drag.moved && dx * dx + dy * dy > 16) { drag.moved = true; svg.classList.add("dragging"); }
      if (drag.moved) { view.tx = drag.tx + dx; view.ty = drag.ty + dy; schedule(); hover(null); return; }
    }
    hoverAt(p[0], p[1], evt);
  });
  panel.addEventListener("pointerup", function (evt) {
    if (!drag) return;
    var moved = drag.moved;
    drag = null;
    svg.classList.remove("dragging");
    if (moved) commit();
    if (!moved) {
      var p = local(evt);
      select(pick(p[0], p[1]));
    }
  });
  panel.addEventListener("pointerleave", function () { hover(null); });
  panel.addEventListener("dblclick", function (evt) { evt.preventDefault(); fit(); });
  function center() { var b = panel.getBoundingClientRect(); return [b.width / 2, b.height / 2]; }
  document.getElementById("zoom-in").addEventListener("click", function () { var c = center(); zoomAt(1.5, c[0], c[1]); });
  document.getElementById("zoom-out").addEventListener("click", function () { var c = center(); zoomAt(1 / 1.5, c[0], c[1]); });
  document.getElementById("zoom-reset").addEventListener("click", fit);
  document.addEventListener("keydown", function (evt) {
    if (evt.target && evt.target.tagName === "INPUT") return;
    var c = center();
    if (evt.key === "+" || evt.key === "=") zoomAt(1.5, c[0], c[1]);
    else if (evt.key === "-") zoomAt(1 / 1.5, c[0], c[1]);
    else if (evt.key === "0") fit();
    else if (evt.key === "Escape") select(null);
  });
  window.addEventListener("resize", fit);

  // ---- picking: nearest visible element within a few pixels (a uniform grid index) ----
  var CELL = 4.0;  // metres
  var index = {};
  function cellKey(a, b) { return a + "," + b; }
  layers.forEach(function (layer) {
    layer.items.forEach(function (it) {
      var p = it.rec.pts, x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
      for (var k = 0; k < p.length; k += 2) {
        x0 = Math.min(x0, p[k]); x1 = Math.max(x1, p[k]);
        y0 = Math.min(y0, p[k + 1]); y1 = Math.max(y1, p[k + 1]);
      }
      it.box = [x0, x1, y0, y1];
      for (var a = Math.floor(x0 / CELL); a <= Math.floor(x1 / CELL); a++)
        for (var b = Math.floor(y0 / CELL); b <= Math.floor(y1 / CELL); b++)
          (index[cellKey(a, b)] = index[cellKey(a, b)] || []).push(it);
    });
  });
  function segDist(px, py, ax, ay, bx, by) {
    var dx = bx - ax, dy = by - ay, L = dx * dx + dy * dy;
    var t = L > 0 ? Math.max(0, Math.min(1, ((px - ax) * dx + (py - ay) * dy) / L)) : 0;
    var ex = ax + t * dx - px, ey = ay + t * dy - py;
    return Math.sqrt(ex * ex + ey * ey);
  }
  function distance(it, x, y, insideD) {
    var p = it.rec.pts, n = p.length, best = Infinity, inside = false;
    var last = it.rec.poly ? n : n - 2;
    for (var k = 0; k < last; k += 2) {
      var j = (k + 2) % n;
      best = Math.min(best, segDist(x, y, p[k], p[k + 1], p[j], p[j + 1]));
      if (it.rec.poly && ((p[k + 1] > y) !== (p[j + 1] > y)) &&
          x < (p[j] - p[k]) * (y - p[k + 1]) / (p[j + 1] - p[k + 1]) + p[k]) inside = !inside;
    }
    if (n === 2) best = Math.hypot(x - p[0], y - p[1]);
    return inside ? Math.min(best, insideD) : best;
  }
  function visible(it) {
    return layerOn[it.layer] && classOn[it.rec.cls];
  }
  // The nearest visible element within 8 px. A crossing's inside counts as 0.75 of that, so
  // a line drawn inside a crossing is still picked on the line; a reference element is
  // picked only when no element of this map is nearly as close.
  function pick(sx, sy) {
    var m = toMap(sx, sy), tol = 8 / view.s, best = null, bestD = Infinity;
    var seen = new Set();
    for (var a = Math.floor((m[0] - tol) / CELL); a <= Math.floor((m[0] + tol) / CELL); a++)
      for (var b = Math.floor((m[1] - tol) / CELL); b <= Math.floor((m[1] + tol) / CELL); b++) {
        var cell = index[cellKey(a, b)];
        if (!cell) continue;
        for (var k = 0; k < cell.length; k++) {
          var it = cell[k];
          if (seen.has(it) || !visible(it)) continue;
          seen.add(it);
          var d = distance(it, m[0], m[1], 0.75 * tol) + (it.layer > 0 ? 0.3 * tol : 0);
          if (d <= tol && d < bestD) { bestD = d; best = it; }
        }
      }
    return best;
  }

  // ---- hover and selection ------------------------------------------------------------
  var selLayer = document.getElementById("selection");
  var hoverPath = el("path", {"class": "hover", d: ""}, selLayer);
  var selPath = el("path", {"class": "selected", d: ""}, selLayer);
  var hovered = null, hoverQueued = null;
  function label(it) {
    var r = it.rec, c = classById[r.cls].name;
    var where = it.layer === 0 ? "" : " (" + layers[it.layer].ref.labels.title + ")";
    var size = r.poly ? fmt(r.area_m2, 1) + " m\u00b2" : fmt(r.length_m, 1) + " m";
    return c + " " + r.id + where + " \u00b7 conf " + fmt(r.conf, 2) + " \u00b7 " + r.frames + " frames \u00b7 " + size;
  }
  function hover(it, evt) {
    if (it !== hovered) {
      hovered = it;
      hoverPath.setAttribute("d", it ? it.path.getAttribute("d") : "");
    }
    if (!it) { tooltip.hidden = true; return; }
    tooltip.textContent = label(it);
    tooltip.hidden = false;
    if (evt) {
      var p = local(evt);
      tooltip.style.left = (p[0] + 14) + "px";
      tooltip.style.top = (p[1] + 12) + "px";
    }
  }
  function hoverAt(sx, sy, evt) {
    var m = toMap(sx, sy);
    document.getElementById("cursor").textContent = "x " + m[0].toFixed(2) + " m, y " + m[1].toFixed(2) +
      " m, " + Math.hypot(m[0], m[1]).toFixed(1) + " m from the sensor";
    if (hoverQueued) { hoverQueued = [sx, sy, evt]; return; }
    hoverQueued = [sx, sy, evt];
    requestAnimationFrame(function () {
      var q = hoverQueued;
      hoverQueued = null;
      hover(pick(q[0], q[1]), q[2]);
    });
  }

  var props = document.getElementById("props");
  var selected = null;
  function changeText(layer, side, i) {
    var c = layer.status[side][i];
    var labels = layer.ref.labels;
    var outside = layer.ref.outside[side].indexOf(i) >= 0;
    if (outside) return "outside the compared patch";
    if (!c) return "unchanged";
    var s = labels[c.kind];
    if (c.kind === "unobserved" && c.candidate) s += ": would be " + (labels[c.candidate] || c.candidate);
    if (c.d_m !== undefined) s += " (" + fmt(c.d_m, 2) + " m)";
    if (c.confidence !== undefined) s += ", confidence " + fmt(c.confidence, 2) + (c.confident ? " (confident)" : "");
    var other = side === "map" ? c.ref : c.map;
    if (other !== null && other !== undefined) {
      var o = side === "map" ? layer.ref.elements[other] : data.elements[other];
      s += side === "map" ? "; was " + classById[o.cls].name + " " + o.id : "; now " + classById[o.cls].name + " " + o.id;
    }
    return s;
  }
  function select(it) {
    selected = it;
    selPath.setAttribute("d", it ? it.path.getAttribute("d") : "");
    props.innerHTML = "";
    h("h2", {}, "Element", props);
    if (!it) { h("p", {"class": "hint"}, "click an element", props); return; }
    var r = it.rec;
    var t = h("table", {id: "props-table"}, null, props);
    function row(k, v, key) {
      var tr = h("tr", {"data-key": key || k}, null, t);
      h("th", {}, k, tr); h("td", {}, v, tr);
    }
    row("layer", it.layer === 0 ? "this map" : layers[it.layer].ref.labels.title +
        (layers[it.layer].ref.name ? " (" + layers[it.layer].ref.name + ")" : ""), "layer");
    row("id", r.id, "id");
    row("class", classById[r.cls].name, "class");
    row("confidence", fmt(r.conf, 3), "confidence");
    row("frames seen", fmt(r.frames), "frames");
    if (r.poly) {
      row("area", fmt(r.area_m2, 2) + " m\u00b2", "area");
      row("perimeter", fmt(r.perimeter_m, 2) + " m", "perimeter");
    } else {
      row("length", fmt(r.length_m, 2) + " m", "length");
    }
    row("source branch", r.src, "source");
    if (r.style) row("style", r.style, "style");
    var n = r.pts.length / 2, cx = 0, cy = 0;
    for (var k = 0; k < r.pts.length; k += 2) { cx += r.pts[k] / n; cy += r.pts[k + 1] / n; }
    row("vertices", String(n), "vertices");
    row("centre", "x " + cx.toFixed(2) + " m, y " + cy.toFixed(2) + " m (" + Math.hypot(cx, cy).toFixed(1) + " m away)", "centre");
    if (r.attrs) Object.keys(r.attrs).forEach(function (k) { row(k, JSON.stringify(r.attrs[k]), "attr:" + k); });
    if (it.layer === 0) {
      layers.slice(1).forEach(function (layer) { row("vs " + layer.ref.labels.title, changeText(layer, "map", r.i), "diff:" + layer.kind); });
    } else {
      row("vs this map", changeText(layers[it.layer], "ref", r.i), "diff");
    }
  }

  // ---- toggles, legend, summary -------------------------------------------------------
  var classOn = {}, layerOn = {0: true};
  var toggles = document.getElementById("class-toggles");
  data.classes.forEach(function (c) {
    classOn[c.id] = true;
    var n = data.elements.filter(function (e) { return e.cls === c.id; }).length;
    var lab = h("label", {}, null, toggles);
    var box = h("input", {type: "checkbox", id: "toggle-" + c.name, "data-cls": c.name}, null, lab);
    box.checked = true;
    var sw = h("span", {"class": "swatch" + (c.id === 3 ? " poly" : "")}, null, lab);
    sw.style.background = c.color;
    h("span", {}, c.name.replace("_", " ") + " (" + n + ")", lab);
    box.addEventListener("change", function () {
      classOn[c.id] = box.checked;
      layers.forEach(function (layer) { layer.byClass[c.id].style.display = box.checked ? "" : "none"; });
      if (selected && !visible(selected)) select(null);
    });
  });
  var lt = document.getElementById("layer-toggles");
  function layerToggle(id, text, node, on, onChange) {
    var lab = h("label", {}, null, lt);
    var box = h("input", {type: "checkbox", id: id}, null, lab);
    box.checked = on;
    h("span", {}, " " + text, lab);
    if (node) node.style.display = on ? "" : "none";
    box.addEventListener("change", function () {
      if (node) node.style.display = box.checked ? "" : "none";
      if (onChange) onChange(box.checked);
    });
  }
  layerToggle("toggle-map", "this map", mapLayer.group, true, function (on) { layerOn[0] = on; });
  layers.slice(1).forEach(function (layer) {
    layerOn[layer.index] = true;
    layerToggle("toggle-ref-" + (layer.index - 1), layer.ref.labels.title + (layer.ref.name ? " (" + layer.ref.name + ")" : ""),
                layer.group, true, function (on) { layerOn[layer.index] = on; if (selected && !visible(selected)) select(null); });
  });
  if (base) layerToggle("toggle-base", "BEV intensity", base, true);
  layerToggle("toggle-rings", "distance rings (" + data.rings_m[0] + "\u2013" + data.rings_m[data.rings_m.length - 1] + " m)", rings, true);

  var nFeatures = new Set(data.elements.map(function (e) { return e.feature === undefined ? e.i : e.feature; })).size;
  var count = document.getElementById("count");
  count.textContent = nFeatures + " elements";
  count.setAttribute("data-count", nFeatures);

  var legend = document.getElementById("legend");
  data.classes.forEach(function (c) {
    var d = h("div", {}, null, legend);
    var sw = h("span", {"class": "swatch" + (c.id === 3 ? " poly" : "")}, null, d);
    sw.style.background = c.color;
    h("span", {}, c.name.replace("_", " "), d);
  });
  if (data.references.length) {
    var d0 = h("div", {}, null, legend);
    var sw0 = h("span", {"class": "swatch dashed"}, null, d0);
    sw0.style.borderColor = "#555";
    h("span", {}, "reference map (dashed)", d0);
    ["added", "moved", "changed_class", "unobserved"].forEach(function (kind) {
      var d = h("div", {}, null, legend);
      var sw = h("span", {"class": "swatch"}, null, d);
      sw.style.background = data.kind_colors[kind];
      sw.style.height = "8px";
      h("span", {}, kind === "added" ? "added / removed (halo)" : kind.replace("_", " ") + " (halo)", d);
    });
  }

  var diffs = document.getElementById("diffs");
  layers.slice(1).forEach(function (layer) {
    var ref = layer.ref;
    h("h2", {}, "vs " + ref.labels.title + (ref.name ? " (" + ref.name + ")" : ""), diffs);
    var t = h("table", {"class": "diff-counts", "data-ref": ref.kind}, null, diffs);
    ["removed", "added", "moved", "changed_class", "unobserved"].forEach(function (kind) {
      var tr = h("tr", {"data-kind": kind}, null, t);
      h("th", {}, ref.labels[kind], tr); h("td", {}, String(ref.counts[kind]), tr);
    });
    var tr = h("tr", {"data-kind": "unchanged"}, null, t);
    h("th", {}, "unchanged (within " + ref.threshold_m + " m)", tr); h("td", {}, String(ref.unchanged), tr);
    var list = h("div", {"class": "change-list"}, null, diffs);
    ref.changes.forEach(function (c) {
      var side = c.map !== null && c.map !== undefined ? 0 : layer.index;
      var i = side === 0 ? c.map : c.ref;
      var it = layers[side].items[i];
      var b = h("button", {}, ref.labels[c.kind] + ": " + classById[it.rec.cls].name + " " + it.rec.id, h("div", {}, null, list));
      b.addEventListener("click", function () { select(it); });
    });
  });

  var summary = document.getElementById("summary");
  var st = h("table", {id: "summary-table"}, null, summary);
  function srow(k, v, key) { var tr = h("tr", {"data-key": key}, null, st); h("th", {}, k, tr); h("td", {}, v, tr); }
  var S = data.summary;
  srow("elements", String(nFeatures), "elements");
  data.classes.forEach(function (c) { srow("\u2003" + c.name, String(data.map.counts[c.name]), "count:" + c.name); });
  if (S.modality) srow("modality", S.modality + (S.fusion_method ? " (" + S.fusion_method + ")" : ""), "modality");
  if (S.frames) {
    srow("frames used", fmt(S.frames.used) + " of " + fmt(S.frames.records), "frames");
    srow("point clouds / images", fmt(S.frames.pointclouds_used) + " / " + fmt(S.frames.images_used), "sensors");
  }
  if (S.evaluation) {
    srow("mIoU vs ground truth", fmt(S.evaluation.mIoU, 3), "mIoU");
    if (S.evaluation.mAP !== undefined) srow("mAP", fmt(S.evaluation.mAP, 3), "mAP");
    if (S.evaluation.IoU) Object.keys(S.evaluation.IoU).forEach(function (k) { srow("\u2003IoU " + k, fmt(S.evaluation.IoU[k], 3), "iou:" + k); });
  }
  if (S.ground_height_m !== undefined) srow("ground below sensor", fmt(S.ground_height_m, 2) + " m", "ground");
  srow("frame", data.map.frame + (data.map.geojson_frame && data.map.geojson_frame !== data.map.frame ? " (GeoJSON in " + data.map.geojson_frame + ")" : ""), "frame");
  srow("grid", grid.nx + " \u00d7 " + grid.ny + " cells of " + grid.cell + " m", "grid");
  var head = [];
  if (S.modality) head.push(S.modality);
  if (S.frames) head.push(S.frames.used + " frames");
  if (S.evaluation && S.evaluation.mIoU !== null && S.evaluation.mIoU !== undefined) head.push("mIoU " + S.evaluation.mIoU.toFixed(3));
  document.getElementById("headline").textContent = head.join(" \u00b7 ");

  var notes = document.getElementById("notes");
  var allNotes = (S.notes || []).concat(data.notes || []);
  if (allNotes.length) h("h2", {}, "Notes", notes);
  allNotes.forEach(function (n) { h("p", {}, n, notes); });

  var cam = document.getElementById("camera");
  if (data.images.camera) cam.src = data.images.camera;
  else { cam.remove(); document.getElementById("camera-none").hidden = false; }

  fit();
  // for scripts (the browser tests): what is drawn and how to reach it on screen
  window.irujaxView = {
    data: data,
    select: function (layer, i) { select(layers[layer].items[i]); },
    screenPoint: function (layer, i) {  // a vertex of the element, in client pixels
      var p = layers[layer].items[i].rec.pts, b = panel.getBoundingClientRect();
      var k = 2 * Math.floor((p.length / 2 - 1) / 2);
      var mx = (p[k] + p[k + 2 < p.length ? k + 2 : k]) / 2, my = (p[k + 1] + p[k + 2 < p.length ? k + 3 : k + 1]) / 2;
      return [b.left + view.tx + view.s * -my, b.top + view.ty + view.s * -mx];
    },
    view: view,
    zoomAt: zoomAt,  // as the wheel does: the CSS transform now, the SVG 150 ms later
    commit: commit
  };
  document.body.setAttribute("data-ready", "1");
})();
