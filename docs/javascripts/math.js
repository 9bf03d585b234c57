// Typesets the equations that pymdownx.arithmatex marks (generic mode: \( \) inline, \[ \] display)
// with the KaTeX bundled in docs/vendor/katex. Without KaTeX (the file not loaded, or a script
// blocker) the TeX stays visible as written and the page carries on: nothing here throws.
(function () {
  function strip(tex) {
    var m = tex.trim().match(/^\\[(\[]([\s\S]*)\\[)\]]$/);
    return m ? m[1] : tex;
  }

  function typeset(root) {
    if (typeof katex === "undefined" || !root || !root.querySelectorAll) return;
    root.querySelectorAll(".arithmatex").forEach(function (el) {
      if (el.getAttribute("data-tex") !== null) return; // already typeset
      var tex = el.textContent;
      try {
        katex.render(strip(tex), el, { displayMode: el.tagName === "DIV", throwOnError: false });
        el.setAttribute("data-tex", tex);
      } catch (error) {
        el.textContent = tex; // a KaTeX fault leaves the source, not a blank
      }
    });
  }

  // Material loads pages without a full reload (document$ emits each one); without the theme's
  // observable, typeset once the page is parsed.
  if (typeof document$ !== "undefined" && document$ && typeof document$.subscribe === "function") {
    document$.subscribe(function () { typeset(document.body); });
  } else if (document.readyState === "loading") {
    document.addEventListener("DOMContentLoaded", function () { typeset(document.body); });
  } else {
    typeset(document.body);
  }
})();
