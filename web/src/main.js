// The dashboard's entry: a hash router over the views (#/ jobs, #/new, #/jobs/ID, #/compare,
// #/upload). Hash routes keep the server side to one page (`/`); every view cleans up its
// sockets and charts when left.
import 'uplot/dist/uPlot.min.css';
import './style.css';
import { jobsView } from './jobs.js';
import { newJobView } from './form.js';
import { jobView } from './job.js';
import { compareView } from './compare.js';
import { uploadView } from './upload.js';
import { startAccount } from './account.js';

const main = document.getElementById('main');
let cleanup = null;

function route() {
  const hash = location.hash.replace(/^#/, '') || '/';
  if (cleanup) {
    try {
      cleanup();
    } catch (e) {
      console.error(e);
    }
    cleanup = null;
  }
  main.replaceChildren();
  let nav = 'jobs';
  let m;
  if ((m = hash.match(/^\/jobs\/([^/?]+)/))) {
    cleanup = jobView(main, decodeURIComponent(m[1]));
  } else if (hash.startsWith('/new')) {
    nav = 'new';
    cleanup = newJobView(main);
  } else if (hash.startsWith('/compare')) {
    nav = 'compare';
    cleanup = compareView(main, new URLSearchParams(hash.split('?')[1] || ''));
  } else if (hash.startsWith('/upload')) {
    nav = 'upload';
    const id = new URLSearchParams(hash.split('?')[1] || '').get('job');
    cleanup = uploadView(main, id);
  } else {
    cleanup = jobsView(main);
  }
  for (const a of document.querySelectorAll('[data-nav]')) {
    if (a.dataset.nav === nav) a.setAttribute('aria-current', 'page');
    else a.removeAttribute('aria-current');
  }
}

// A table wider than its box scrolls sideways inside it; mark such boxes so that the page
// says so (style.css shows the hint), whichever view made them.
function markWideTables() {
  for (const w of main.querySelectorAll('.table-wrap')) {
    w.classList.toggle('overflowing', w.scrollWidth > w.clientWidth + 1);
  }
}
let marking = 0;
new MutationObserver(() => {
  cancelAnimationFrame(marking);
  marking = requestAnimationFrame(markWideTables);
}).observe(main, { childList: true, subtree: true });
window.addEventListener('resize', markWideTables);

window.addEventListener('hashchange', route);
startAccount();
route();
