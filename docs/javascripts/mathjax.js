// MathJax 3 for the site: \( \) and \[ \] from pymdownx.arithmatex on Markdown
// pages, and the notebooks' own $ ... $ and $$ ... $$.
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"], ["$", "$"]],
    displayMath: [["\\[", "\\]"], ["$$", "$$"]],
    processEscapes: true,
    processEnvironments: true,
  },
  // Code blocks and inline code are skipped (MathJax's default skipHtmlTags).
};
document$.subscribe(() => { if (window.MathJax && MathJax.typesetPromise) MathJax.typesetPromise(); });
