"""Durable iteration memory served over Zenoh (embedded in the ground station or ``mavilc-store``)."""
from ilc_gcs.memory.store.disk import DiskStore, validate_payload
from protocol.store_refusal import Rejected
from ilc_gcs.memory.store.service import MemoryStore

__all__ = ["DiskStore", "MemoryStore", "Rejected", "validate_payload"]
