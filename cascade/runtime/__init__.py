"""The cascade run loop (:class:`~pneutrunk.cascade.runtime.runtime.Chain`), its load compensation and run log."""
