"""ergosearch: ergodic UAV-swarm search for targets drifting with the sea current.

The package by layer, in the order data flows (each imports only the ones before it):
`domain` and `io` -> `mesh` -> `physics` -> `case` -> `search` -> `report`, `sweep` -> `cli`.
Importing it has no side effects; the entry points call `ergosearch.runtime.configure()`.
"""

__version__ = "0.1.0"
