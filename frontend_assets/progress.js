// The worker's long work (the heartbeat's `progress`: task, done, total, eta_s) in words, for the
// trainer's HUD and the dashboard alike.

function duration(s) {
  if (s < 90) return `${Math.max(1, Math.round(s))} s`;
  return `${Math.floor(s / 60)} min ${Math.round(s % 60)} s`;
}

/** "pre-training the critic: 1200 / 2000 · about 14 s left". */
export function progressText(p) {
  const eta = p.eta_s == null ? "estimating the time left" : `about ${duration(p.eta_s)} left`;
  return `${p.task}: ${p.done} / ${p.total} · ${eta}`;
}

/** Show `progress` (or hide the box when null) in the box `box` with its bar and text. */
export function renderProgress(box, bar, text, progress) {
  box.hidden = !progress;
  if (!progress) return;
  bar.value = progress.total ? progress.done / progress.total : 0;
  if (text.textContent !== progressText(progress)) text.textContent = progressText(progress);
}
