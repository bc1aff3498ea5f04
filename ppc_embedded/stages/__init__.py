"""The stages of one tick of the PPC law, each small, with its state in slots and its own tests.

In the order :meth:`ppc_embedded.VehicleController.step` composes them:

1. :class:`~ppc_embedded.stages.inputs.HeldInput`: the input guard of each gap and the speed;
2. :class:`~ppc_embedded.stages.v2v.V2VEstimate`: V2V messages, their ages, extrapolation and
   timeout, the fallback strategy and the distance relay with its odometer;
3. :class:`~ppc_embedded.stages.degraded.DegradedMode`: the fallback ``hold``'s wide funnel
   (a pure transition, :func:`~ppc_embedded.stages.degraded.degraded_transition`);
4. :class:`~ppc_embedded.stages.funnels.PositionFunnelStage` (front, and BD's rear) and
   :class:`~ppc_embedded.stages.funnels.VelocityFunnelStage`: the law's terms;
5. :class:`~ppc_embedded.stages.output.IntegralAction` and
   :class:`~ppc_embedded.stages.output.OutputLimiter`.

Every stage but the input guard has an ``...Array`` twin beside it in the same module, the same
stage for a whole platoon (``xp`` = numpy, as :mod:`ppc_embedded.law` takes it), composed in
the same order by the simulator's :class:`~ppc_embedded.sim.batch.BatchController`. The core
imports nothing but the standard library.
"""
