#!/usr/bin/env bash
# mpirun as the tests, benchmarks and docs/mpi.md use it: OpenMPI 4.1's mpirun with what a
# container or a CI runner needs, kept in this one place.
#   --allow-run-as-root  containers run as root, which mpirun refuses without it;
#   --oversubscribe      more ranks than cores (the tests run 4 ranks on 2 cores);
#   --bind-to none       each rank may use every core (its TBB threads; --threads N limits them),
#                        rather than OpenMPI's default of one core per rank for -np <= 2;
#   --mca btl self,vader shared memory between ranks on one machine, no network probing;
#   --mca pml ob1        the messages over those (ob1 on vader): without it MPI_Init tries UCX
#                        first, which took 0.2 s of each rank's start here (docs/benchmarks.md);
#   --quiet              no help banners: a failing rank's own one-line error is what remains.
# A rank killed outright prints nothing itself, nor do the ranks mpirun stops with SIGTERM after a
# Ctrl-C; --quiet also drops mpirun's lines about either, so this script says it instead.
# Usage: tools/mpirun.sh -np N build/sparsecast convert IN -o OUT.scv
interrupted=0
trap 'interrupted=1' INT  # Ctrl-C: mpirun (in the same process group) stops the job; then this
mpirun --allow-run-as-root --oversubscribe --bind-to none --mca btl self,vader --mca pml ob1 --quiet "$@"
status=$?
if [ "$interrupted" = 1 ]; then
  echo "sparsecast: error: interrupted (SIGINT): the job was stopped, nothing was written" >&2
  [ "$status" = 0 ] && status=130  # the job had already ended
elif [ "$status" -gt 128 ]; then
  echo "sparsecast: error: a rank was killed by signal $((status - 128)) (SIG$(kill -l $((status - 128)))); the job was stopped" >&2
fi
exit "$status"
