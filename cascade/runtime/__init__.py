"""The cascade run loop (:class:`~pneutrunk.cascade.runtime.runtime.Chain`).

Also its load compensation and run log.
"""
