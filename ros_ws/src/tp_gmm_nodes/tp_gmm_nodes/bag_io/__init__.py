"""rosbag2 bags for demonstrations: a crash-tolerant writer and a reader with clear errors.

Writing (:class:`DemoBagWriter`)
    mcap storage through ``rosbags`` (metadata.yaml version 9, typestore ``ROS2_JAZZY``),
    readable by a stock ``ros2 bag``. ``rosbags`` keeps the current mcap chunk (up to 1 MiB)
    in memory and writes the summary, the footer and ``metadata.yaml`` only on close, so a
    process killed with SIGKILL would lose everything not yet in a chunk and leave a file no
    standard reader opens. The writer therefore closes the pending chunk and flushes it to
    the operating system every ``flush_interval`` seconds: after a crash the mcap holds every
    message up to the last flush (at most ``flush_interval`` before the crash) in complete
    chunks, which :func:`read_bag` recovers. A flush is a ``write(2)``, not an ``fsync``: it
    survives the death of the process, not a power cut (``close`` fsyncs).

    While a bag is open, a lock file ``<bag_dir>/.<bag name>.recording`` is held
    (``flock``): readers tell "being recorded now" (lock held) from "interrupted by a
    crash" (lock file left, lock free, or no lock and no ``metadata.yaml``). ``close``
    removes it. A bag is never overwritten: the writer refuses an existing path.

Reading (:func:`inspect_bag`, :func:`read_bag`)
    Any rosbag2 bag folder (mcap or sqlite3, as written by ``ros2 bag record`` or by this
    suite; split over several files; zstd-compressed per file or per message) or a bare
    ``.mcap``/``.db3`` file. The storage is read here (:mod:`.storage`), not by rosbags'
    readers, which refuse a whole bag for one topic whose stored definition they do not
    accept. Only the topics asked for are decoded, with the types of the bag's own
    definitions (:mod:`.definitions`); a topic whose definition gives no type (the service
    events and action topics of Jazzy's ``ros2 bag record -a``, types rosbag2 found no
    definition of) is listed in ``BagSummary.ignored`` with a short reason and never makes
    a bag unusable. Bags that are not complete get a :class:`BagSummary` ``state``:

    ``'complete'``     metadata.yaml and the storage read normally;
    ``'interrupted'``  no metadata.yaml (the recorder died): the complete chunks of the mcap
                       are recovered (``note`` says how many messages, up to when);
    ``'damaged'``      metadata.yaml present but garbage, or the storage is truncated or
                       corrupt: what can be recovered is, and ``note`` says so;
    ``'recording'``    a live recorder holds the bag's lock.

    Anything that cannot be read at all raises :class:`BagError`, whose message names the
    bag and the problem in one line (``reason``; more for a log in ``detail``). What reading
    may cost is bounded while reading (:mod:`.bounded`): regular files only, opened without
    blocking; ``metadata.yaml`` size, depth and nodes; decompression at most to the sizes the
    bag declares.

Command line (:mod:`.cli`)::

    python -m tp_gmm_nodes.bag_io info <bag> [<bag> ...]
    python -m tp_gmm_nodes.bag_io recover <interrupted bag> [<new bag>]

Modules, each using only those before it: :mod:`.records` (states, summaries, messages,
errors, the typestore), :mod:`.bounded` (limits on files, decompression, YAML),
:mod:`.names` (bag names, recording locks), :mod:`.writer`,
:mod:`.mcap_scan` (mcap files record by record, unfinished ones too), :mod:`.definitions`
(stored definitions -> types, ignored topics), :mod:`.storage` (metadata.yaml, mcap,
sqlite3), :mod:`.reader`, :mod:`.recovery`, :mod:`.cli`. Everything public is re-exported
here.
"""
from __future__ import annotations

from .names import is_recording, lock_path_for, next_bag_path
from .reader import find_bags, inspect_bag, read_bag
from .records import (
                      BAG_STATES,
                      BagError,
                      BagMessage,
                      BagRead,
                      BagSummary,
                      TopicSummary,
                      default_typestore,
                      make_qos,
)
from .recovery import recover_bag
from .writer import DemoBagWriter

__all__ = [
    'BAG_STATES',
    'BagError',
    'BagMessage',
    'BagRead',
    'BagSummary',
    'DemoBagWriter',
    'TopicSummary',
    'default_typestore',
    'find_bags',
    'inspect_bag',
    'is_recording',
    'lock_path_for',
    'make_qos',
    'next_bag_path',
    'read_bag',
    'recover_bag',
]
