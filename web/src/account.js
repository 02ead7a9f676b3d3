// Who is signed in (GET /api/v1/whoami) and the sign-in panel of a shared server: shown when
// the server answers 401, it takes a token, checks it and reloads the page so that every
// stream reconnects with it. A single-user server (`--auth none`) shows nothing here.
import { request, setToken, storedToken, el } from './api.js';

const account = () => document.getElementById('account');
const panel = () => document.getElementById('signin');

function showSignIn(reason) {
  const box = panel();
  if (!box || !box.hidden) return;
  const input = el('input', { id: 'token-input', type: 'password', autocomplete: 'off', placeholder: 'shl_…', 'aria-describedby': 'signin-help' });
  const error = el('p', { class: 'problem', role: 'alert', hidden: true });
  const form = el('form', {},
    el('label', { for: 'token-input' }, 'Token'), input,
    el('div', { class: 'row' }, el('button', { type: 'submit', class: 'button' }, 'Sign in')), error);
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    const previous = storedToken();
    setToken(input.value.trim());
    try {
      await request('/api/v1/whoami');
      location.reload();
    } catch (err) {
      setToken(previous);
      error.hidden = false;
      error.textContent = `Not signed in: ${err.message}`;
    }
  });
  box.replaceChildren(
    el('h2', { id: 'signin-title' }, 'Sign in'),
    el('p', { id: 'signin-help' }, reason || 'This shearlab server is shared: paste the token your lab\u2019s admin gave you (`shearlab admin create-token`).'),
    form);
  box.hidden = false;
  input.focus();
}

export function startAccount() {
  window.addEventListener('shearlab:unauthorized', (e) => {
    const had = storedToken();
    showSignIn(had ? `Your token was refused: ${e.detail.message}. Paste a valid one.` : undefined);
  });
  request('/api/v1/whoami').then((me) => {
    if (me.auth === 'none') return;
    const out = el('button', { type: 'button', class: 'button secondary', id: 'signout' }, 'Sign out');
    out.addEventListener('click', () => {
      setToken('');
      location.reload();
    });
    account().replaceChildren(el('span', { id: 'whoami' }, `${me.lab} \u00b7 ${me.scope}`), out);
  }).catch(() => { /* 401: the panel is shown by the event */ });
}
