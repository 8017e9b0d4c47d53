// One keyboard handler at a time, with a visible press on the matching button.

let current = null;

document.addEventListener("keydown", (event) => {
  if (!current || event.altKey || event.ctrlKey || event.metaKey) return;
  if (event.target instanceof HTMLInputElement) return;
  const button = current(event.key);
  if (!button) return;
  event.preventDefault();
  button.classList.add("pressed");
  button.focus({ preventScroll: true });
  setTimeout(() => button.classList.remove("pressed"), 150);
  button.click();
});

/** map: key -> button (or null). Replaces any earlier binding. */
export function bindKeys(map) {
  current = map;
}

export function unbindKeys() {
  current = null;
}
