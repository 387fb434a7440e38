"""ROS domain ids for the tests and benchmarks: a range reserved for them, never the caller's.

A shell on a cell PC exports the cell's ``ROS_DOMAIN_ID``; a test or a benchmark that inherited
it would publish setpoints into the live cell. So they ignore ``ROS_DOMAIN_ID`` and take an id
from a range no cell should use: 200-229 by default, or ``PT1300_TEST_DOMAIN_IDS=a-b`` (or ``=a``,
inclusive), which must lie within 0-232, the ids for which Fast DDS's ports
(7400 + 250 * id + offsets) stay below 65536 on Linux. Within the range, a run starts from its
process id and skips ids that another process on this host already uses, so runs at the same
time get different domains.

Used by test/ros_fixtures.py and the ROS benchmarks (node_latency, reliability, dead_reader).
"""

from __future__ import annotations

import errno
import os
import socket

ENV = 'PT1300_TEST_DOMAIN_IDS'
DEFAULT_IDS = range(200, 230)
# Fast DDS on Linux: a larger id puts its ports past 65535 and participant creation fails.
MAX_DOMAIN_ID = 232


def reserved_ids(environ=None):
    """The domain ids of ``PT1300_TEST_DOMAIN_IDS`` (``a-b`` or ``a``), else 200-229, as a range.

    Raises ``ValueError`` naming the variable for a malformed range or one outside 0-232.
    """
    environ = os.environ if environ is None else environ
    text = environ.get(ENV, '').strip()
    if not text:
        return DEFAULT_IDS
    low, _, high = text.partition('-')
    try:
        first, last = int(low), int(high or low)
    except ValueError:
        raise ValueError(f'{ENV}={text!r}: expected a-b or a (domain ids)') from None
    if not 0 <= first <= last <= MAX_DOMAIN_ID:
        raise ValueError(
            f'{ENV}={text!r}: expected 0 <= a <= b <= {MAX_DOMAIN_ID} '
            '(larger ids put Fast DDS ports past 65535)'
        )
    return range(first, last + 1)


def domain_in_use(domain_id):
    """Whether a process on this host has a participant in ``domain_id``.

    The domain's first participant holds Fast DDS's discovery port 7410 + 250 * id (UDP).
    """
    port = 7400 + 250 * domain_id + 10
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind(('0.0.0.0', port))
        except OSError as exc:
            return exc.errno == errno.EADDRINUSE
    return False


def pick_domain_id(environ=None, pid=None):
    """A domain id of :func:`reserved_ids` for this run: from the pid on, the first unused.

    When every id is in use the pid's own is returned (shared, as a plain pid modulo would).
    """
    ids = reserved_ids(environ)
    start = (os.getpid() if pid is None else pid) % len(ids)
    for k in range(len(ids)):
        domain_id = ids[(start + k) % len(ids)]
        if not domain_in_use(domain_id):
            return domain_id
    return ids[start]
