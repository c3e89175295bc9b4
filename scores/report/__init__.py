"""Leaderboard reports: a terminal table, a Markdown table and a static HTML site.

Rows are each entry's card under one protocol hash: each submitted name's latest card in
the store, or the cards of a folder (``--cards DIR``, e.g. the committed
``scores/entries/cards/v1``, with its private-split sibling ``DIR-private`` when there is
one: the layout of :func:`scores.card.card_dir`). Cards of format 1 are rebuilt in format 2
from their own episodes (:func:`scores.card.upgrade_card`). The board ranks by the
headline, ``overall["mean"]``: the mean of the per-task mean episode scores, with its 95 %
stratified-bootstrap interval. Recipe rows (kind ``recipe``, at least
:data:`scores.entries.MIN_RECIPE_RUNS` training runs) form their own section above the
single policies and controllers (labelled "1 run"), each ranked on its own. The public
and private cards of an entry share its row: the private split's mean and success rate
beside the public ones, and the page names the private split's commitment (the SHA-256 of
the secret); an entry with only a private card ranks after those with a public one, its
task cells its private card's. The probability of improvement is recomputed against the ``reference`` row of
the same split (so every row is compared with the same reference run): per task the
Mann–Whitney statistic over the two entries' episodes, overall its mean over tasks, with
the cards' seeds (:func:`scores.stats.probability_of_improvement_ci`); without a reference
row the cards' own values stand.

Text from a card (names, kinds, descriptions, sidecars) is a submitter's: control
characters are removed (:func:`scores.safety.clean_text`) and lone surrogates replaced;
Markdown cells carry it as code (safe names) or with ``|``, ``<``, ``>``, ``&`` as entities
and Markdown punctuation escaped, so it cannot forge a row; HTML escapes it; figure labels
escape ``$`` and draw with ``text.usetex`` off, so no name reaches mathtext or TeX. A card
that lacks a field the board reads is refused with one line naming the file and the field.

The site (``--html DIR``), offline (no external loads):

* ``index.html``: the table (``<table id="leaderboard">``, one ``<tr class="entry">`` per
  row, the description wrapping in its column) and the figures beside it: per-task mean
  scores and success rates with intervals (``tasks.png``), overall mean and success rate
  (``overall.png``), both on axes zoomed to the data so differences show; performance
  profiles (``profile.png``: every row's score distribution over episodes with bands, and
  for recipes over runs); the probability of improvement (``improvement.png``);
* ``entries/SLUG.html``, one page per entry: its card summary, per-task aggregates, a
  recipe's runs, its performance profile (``entries/SLUG.png``), sidecar, provenance
  (versions, CPU) and every episode (index, seed or "private", score, success, failure);
* ``cards/SLUG.json`` (``cards/SLUG-private.json``): each card as read, linked from both
  pages; ``leaderboard.json``: the rows' aggregates.

SLUG is the entry name where it is a plain file name, else a sanitised name with a hash.
Every file is written atomically and made readable by others (mode 0644 less the umask).

The package, one module per concern:

* ``cards``: the cards collected and checked (:func:`collect_cards`), the probability of
  improvement recomputed;
* ``board``: the rows in order, their cells, :func:`terminal_table` and :func:`markdown_table`;
* ``figures``: the site's figures (matplotlib);
* ``html_site``: the site's pages and files (:func:`write_html`);
* ``fields`` (what each part reads of a card, a submitter's text made safe) and ``writer``
  (the site's file writer) under them.
"""

from cheetah3_gym.scores.report.board import markdown_table, terminal_table
from cheetah3_gym.scores.report.cards import collect_cards
from cheetah3_gym.scores.report.html_site import write_html

__all__ = ["collect_cards", "markdown_table", "terminal_table", "write_html"]
