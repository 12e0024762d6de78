"""Durable iteration memory served over Zenoh (embedded in the ground station or ``mavilc-store``)."""
from ilc_gcs.store.disk import DiskStore, Rejected, validate_payload
from ilc_gcs.store.service import MemoryStore

__all__ = ["DiskStore", "MemoryStore", "Rejected", "validate_payload"]
