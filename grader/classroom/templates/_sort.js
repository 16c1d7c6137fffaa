document.querySelectorAll("table.sortable th").forEach((th, i) => th.addEventListener("click", () => {
  const table = th.closest("table"), body = table.tBodies[0], asc = th.dataset.order !== "asc";
  table.querySelectorAll("th").forEach(h => delete h.dataset.order);
  th.dataset.order = asc ? "asc" : "desc";
  const key = row => { const c = row.cells[i], v = c.dataset.sort ?? c.textContent.trim(), n = Number(v);
                       return v !== "" && !isNaN(n) ? n : v.toLowerCase(); };
  [...body.rows].sort((a, b) => { const x = key(a), y = key(b);
                                  return (x < y ? -1 : x > y ? 1 : 0) * (asc ? 1 : -1); })
    .forEach(row => body.appendChild(row));
}));
