// holo2d ACR subject session: view an image, then vote on a grey screen (ITU-T P.910 ACR).
// The server is the truth: every step asks it for the next unanswered trial, and a vote
// is sent (and retried while the server is unreachable) until the server has committed it.
(() => {
  "use strict";
  const app = document.getElementById("app");
  const base = app.dataset.base;
  const testCount = Number(app.dataset.testCount || 0);
  const $ = (id) => document.getElementById(id);
  const SCREENS = ["start", "break", "view", "vote", "done", "paused"];
  const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

  function show(name) {
    for (const s of SCREENS) $(s).classList.toggle("hidden", s !== name);
    document.body.dataset.stage = name;
  }

  function status(text) {
    const el = $("status");
    el.textContent = text || "";
    el.classList.toggle("hidden", !text);
  }

  // fetch that waits out a server restart: network errors and 5xx are retried with backoff
  async function request(method, url, body) {
    let delay = 200;
    for (;;) {
      try {
        const resp = await fetch(url, {
          method,
          cache: "no-store",
          headers: body ? { "Content-Type": "application/json" } : {},
          body: body ? JSON.stringify(body) : undefined,
        });
        if (resp.status < 500) {
          status("");
          return resp;
        }
      } catch (err) {
        // server unreachable: retry below
      }
      status("Waiting for the test server\u2026");
      await sleep(delay);
      delay = Math.min(delay * 2, 1000);
    }
  }

  async function detail(resp) {
    try {
      const data = await resp.json();
      return typeof data.detail === "string" ? data.detail : JSON.stringify(data.detail);
    } catch (err) {
      return "HTTP " + resp.status;
    }
  }

  function fullscreen(on) {
    try {
      if (on && !document.fullscreenElement && document.documentElement.requestFullscreen) {
        document.documentElement.requestFullscreen().catch(() => {});
      } else if (!on && document.fullscreenElement) {
        document.exitFullscreen().catch(() => {});
      }
    } catch (err) {
      // no full screen here: the page covers the window anyway
    }
  }

  function waitForButton(button) {
    return new Promise((resolve) => {
      button.focus();
      button.addEventListener("click", () => resolve(), { once: true });
    });
  }

  // where the mouse is: a new vote screen shows no button hovered until the mouse moves
  let pointer = null;
  document.addEventListener("pointermove", (event) => {
    const buttons = $("buttons");
    if (buttons.classList.contains("fresh") && pointer &&
        Math.hypot(event.clientX - pointer[0], event.clientY - pointer[1]) > 3) {
      buttons.classList.remove("fresh");
    }
    if (!buttons.classList.contains("fresh") || !pointer) pointer = [event.clientX, event.clientY];
  });

  // the countdown: the bar's fill shrinks from full to nothing over the vote time; started
  // once the vote screen is shown (a transition on a hidden element does not run)
  function startCountdown(fill, seconds) {
    fill.style.transition = "none";
    fill.style.transform = "scaleX(1)";
    void fill.getBoundingClientRect();
    requestAnimationFrame(() => {
      fill.style.transition = "transform " + seconds + "s linear";
      fill.style.transform = "scaleX(0)";
    });
  }

  // the vote screen: resolves with 1..5 (click or key) or null when the vote time runs out
  function askVote(trial) {
    return new Promise((resolve) => {
      const buttons = Array.from(document.querySelectorAll("button.acr"));
      $("counter").textContent =
        (trial.phase === "training" ? "Training " : "") + trial.index + " / " + trial.count;
      $("buttons").classList.add("fresh");
      let finished = false;
      let timer = null;
      const finish = (vote) => {
        if (finished) return;
        finished = true;
        clearTimeout(timer);
        document.removeEventListener("keydown", onKey);
        for (const b of buttons) {
          b.disabled = true;
          b.onclick = null;
          b.classList.toggle("chosen", vote !== null && Number(b.dataset.vote) === vote);
        }
        resolve(vote);
      };
      const onKey = (event) => {
        if (/^[1-5]$/.test(event.key) && !event.ctrlKey && !event.altKey && !event.metaKey) {
          event.preventDefault();
          finish(Number(event.key));
        }
      };
      for (const b of buttons) {
        b.classList.remove("chosen");
        b.disabled = false;
        b.onclick = () => finish(Number(b.dataset.vote));
      }
      document.addEventListener("keydown", onKey);
      show("vote");
      document.activeElement && document.activeElement.blur && document.activeElement.blur();
      startCountdown($("timebar-fill"), trial.vote_s);
      timer = setTimeout(() => finish(null), trial.vote_s * 1000);
    });
  }

  // a missing or damaged image file on the server: wait for the operator, no retry loop
  async function pause(resp) {
    $("paused-message").textContent = typeof resp === "string" ? resp : await detail(resp);
    show("paused");
    fullscreen(false);
    await waitForButton($("retry-button"));
    fullscreen(true);
  }

  // the trial's image, checked by the server before it is sent; false: ask /next again
  async function load(img, trial) {
    const resp = await request("GET", trial.image_url);
    if (resp.status === 409) {
      await pause(resp);
      return false;
    }
    if (!resp.ok) return false; // not on screen any more (shown again elsewhere)
    const url = URL.createObjectURL(await resp.blob());
    if (img.src.startsWith("blob:")) URL.revokeObjectURL(img.src);
    img.src = url;
    try {
      await img.decode();
      return true;
    } catch (err) {
      await pause("This browser cannot show this image. Please call the operator.");
      return false;
    }
  }

  async function run() {
    const img = $("stimulus");
    for (;;) {
      const resp = await request("GET", base + "/next");
      if (resp.status === 409) {
        await pause(resp);
        continue;
      }
      if (!resp.ok) {
        status("This session cannot go on: " + (await detail(resp)) + ". Please call the operator.");
        return;
      }
      const trial = await resp.json();
      if (trial.done) {
        show("done");
        fullscreen(false);
        return;
      }
      app.dataset.trial = String(trial.trial);
      if (!(await load(img, trial))) continue;
      show("view");
      await sleep(trial.view_s * 1000);
      const vote = await askVote(trial);
      const answer = await request("POST", base + "/vote", {
        trial: trial.trial, image: trial.image, show: trial.show, vote,
      });
      if (answer.status === 409 && (await answer.clone().json().catch(() => ({}))).reason
          === "shown_elsewhere") {
        // the same link is open in another tab or window, which shows this image now
        show("paused");
        $("paused-message").textContent = "This session went on in another tab or window. " +
          "Close this one and carry on there.";
        $("retry-button").classList.add("hidden");
        fullscreen(false);
        return;
      }
      if (!answer.ok && answer.status !== 409) {
        // 409: answered already (a retry whose first try was committed) or the image must be
        // shown again; the next request tells. Anything else is a bug: stop and say so.
        status("The vote was refused: " + (await detail(answer)) + ". Please call the operator.");
        return;
      }
      if (trial.phase === "training" && trial.index === trial.count && testCount > 0) {
        show("break");
        await waitForButton($("continue-button"));
        fullscreen(true);
      }
    }
  }

  $("start-button").addEventListener("click", () => {
    fullscreen(true);
    $("start-button").disabled = true;
    run();
  }, { once: true });
  show("start");
})();
