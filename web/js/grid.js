// The 2D grid view beside a feedback step: wiped cells, the current cell, the planned move.

const SVG = "http://www.w3.org/2000/svg";
// (Δrow, Δcol) of each move, as in core/planner/grid.py.
const MOVE = { up: [1, 0], down: [-1, 0], left: [0, 1], right: [0, -1] };

function el(name, attrs) {
  const node = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, String(v));
  return node;
}

/**
 * The desk seen from above with the robot at the bottom, as core/planner/grid.py
 * names the moves: rows grow away from the robot (up on screen), columns grow along
 * +y (to the left on screen), so "up" and "left" mean what they say here.
 */
export function renderGrid(container, view) {
  const { rows, cols, before, goal_cell: goal, move } = view;
  const size = 40;
  const svg = el("svg", {
    viewBox: `0 0 ${cols * size + 2} ${rows * size + 2}`,
    role: "img",
    "aria-label": `Grid ${rows} by ${cols}: ${before.wiped.length} of ${rows * cols} cells wiped; the robot plans to move ${move}.`,
  });
  const wiped = new Set(before.wiped.map(([r, c]) => `${r},${c}`));
  const xy = (r, c) => [(cols - 1 - c) * size + 1, (rows - 1 - r) * size + 1];
  for (let r = 0; r < rows; r++) {
    for (let c = 0; c < cols; c++) {
      const [x, y] = xy(r, c);
      svg.append(
        el("rect", {
          x,
          y,
          width: size,
          height: size,
          fill: wiped.has(`${r},${c}`) ? "#6fa8dc" : "#f1ede4",
          stroke: "#8a94a3",
          "stroke-width": 1,
        }),
      );
    }
  }
  const [cr, cc] = before.cell;
  const [gx, gy] = xy(goal[0], goal[1]);
  svg.append(
    el("rect", {
      x: gx + 3,
      y: gy + 3,
      width: size - 6,
      height: size - 6,
      fill: "none",
      stroke: "#e69138",
      "stroke-width": 3,
      "stroke-dasharray": "4 3",
    }),
  );
  const [x, y] = xy(cr, cc);
  svg.append(el("circle", { cx: x + size / 2, cy: y + size / 2, r: size / 4, fill: "#1b1f24" }));
  const [dr, dc] = MOVE[move];
  const x2 = x + size / 2 - dc * size * 0.7;
  const y2 = y + size / 2 - dr * size * 0.7;
  svg.append(
    el("line", {
      x1: x + size / 2,
      y1: y + size / 2,
      x2,
      y2,
      stroke: "#e69138",
      "stroke-width": 4,
      "stroke-linecap": "round",
    }),
  );
  container.replaceChildren(svg);
}
