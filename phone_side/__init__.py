"""The car side: the runtime that goes on a car (`phone_side.car`) and, apart from it, the lab
that develops it (`phone_side.lab`). See docs/architecture.md."""
