"""The ground station's iteration memory in Zenoh: client, store, record conversion, CLI, watch, router.

- ``client.py``  put / fetch records through any storage on ``mavilc/**/ilc/**``
- ``store/``     the durable store (embedded, or ``mavilc-store``)
- ``sync.py``    IterationMemory <-> IterationRecord
- ``cli.py``     ``ilc-gcs memory ls|show|export|plot`` and ``ilc-gcs watch`` (``watch.py``)
- ``router.py``  a Python Zenoh router
Sessions are opened with ``protocol.zenoh_config`` (shared with the plant).
"""
