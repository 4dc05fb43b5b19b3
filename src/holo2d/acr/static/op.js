// holo2d ACR operator pages: copy a subject's session link
(() => {
  "use strict";
  for (const button of document.querySelectorAll("button.copy")) {
    button.addEventListener("click", async () => {
      const text = button.dataset.copy;
      let done = false;
      try {
        if (navigator.clipboard && window.isSecureContext) {
          await navigator.clipboard.writeText(text);
          done = true;
        }
      } catch (err) {
        // fall back below
      }
      if (!done) {  // plain HTTP on the lab network: no Clipboard API there
        const link = button.previousElementSibling;
        const range = document.createRange();
        range.selectNodeContents(link);
        const selection = window.getSelection();
        selection.removeAllRanges();
        selection.addRange(range);
        done = document.execCommand && document.execCommand("copy");
      }
      button.textContent = done ? "Copied" : "Select and copy the link";
      setTimeout(() => { button.textContent = "Copy link"; }, 2000);
    });
  }
})();
