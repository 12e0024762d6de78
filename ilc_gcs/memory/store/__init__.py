"""Durable iteration memory served over Zenoh (embedded in the ground station or ``mavilc-store``)."""
from ilc_gcs.memory.store.disk import DiskStore, validate_payload
from ilc_gcs.memory.store.service import MemoryStore
from protocol.store_refusal import Rejected

__all__ = ["DiskStore", "MemoryStore", "Rejected", "validate_payload"]
