"""The cascade run loop (:class:`~pneutrunk.cascade.runtime.runtime.Chain`), load compensation, run log."""
