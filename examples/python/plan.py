#!/usr/bin/env python3
"""A SPADE client in Python: store stats, a plan, two typed plan failures, a navigation stream.

Run ./generate.sh first (or let this script do it), then: .venv/bin/python plan.py --addr HOST:PORT
"""
import argparse
import os
import queue
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
GEN = os.path.join(HERE, "gen")
if not os.path.isdir(os.path.join(GEN, "spade", "v1")):  # first run: generate the stubs
    subprocess.run(["sh", os.path.join(HERE, "generate.sh")], check=True,
                   env={**os.environ, "PYTHON": sys.executable})
sys.path.insert(0, GEN)

import grpc  # noqa: E402
from grpc_status import rpc_status  # noqa: E402

from spade.v1 import planner_pb2 as planner, planner_pb2_grpc  # noqa: E402
from spade.v1 import scene_graph_pb2 as sg, scene_graph_pb2_grpc  # noqa: E402
from spade.v1 import store_pb2, store_pb2_grpc  # noqa: E402
from spade.v1 import types_pb2 as types  # noqa: E402

TIMEOUT_S = 10.0


def plan_failure(err: grpc.RpcError):
    """The spade.v1.PlanFailure in a failed call's google.rpc.Status details, or None."""
    status = rpc_status.from_call(err)  # parses the grpc-status-details-bin trailer
    for detail in status.details if status else []:
        if detail.Is(planner.PlanFailure.DESCRIPTOR):
            failure = planner.PlanFailure()
            detail.Unpack(failure)
            return failure
    return None


def reason_name(failure) -> str:
    return planner.FailureReason.Name(failure.reason)


def all_targets(graph):
    """Every Target node, page by page."""
    after = 0
    while True:
        page = graph.FindByLayer(sg.FindByLayerRequest(layer=types.LAYER_TARGET, after_id=after),
                                 timeout=TIMEOUT_S)
        yield from page.nodes
        if page.next_after_id == 0:
            return
        after = page.next_after_id


def pose_near(graph, target):
    """A robot pose at the view pose nearest to a target's position."""
    near = graph.NodesWithinRadius(sg.NodesWithinRadiusRequest(
        center=target.position, radius_m=50.0, layer=types.LAYER_POSE, limit=1), timeout=TIMEOUT_S)
    if not near.nodes:
        sys.exit(f"no pose within 50 m of target {target.name!r}")
    pose = near.nodes[0]
    return types.RobotPose(position=pose.position, yaw_rad=pose.pose.yaw_rad)


def print_route(route):
    glob = route.global_route
    print(f"  planner {planner.PlannerKind.Name(route.planner)}: start pose {route.start_pose_id}"
          f" -> terminal pose {route.terminal_pose_id}")
    print(f"  targets ({len(glob.target_ids)}): {list(glob.target_ids)}")
    walked = 1 + sum(len(s.poses) - 1 for s in route.segments)  # a segment starts where the last ended
    print(f"  poses: {walked} walked, in {len(route.segments)} segments")
    print(f"  cost_m: {route.cost_m:.1f} (global {glob.cost_m:.1f})")
    print(f"  edges_exposed: {route.stats.edges_exposed}, micros: {route.stats.micros}")


def expect_failure(planner_stub, title, request, code, reason):
    """Plans a request that must fail with this status code and PlanFailure reason."""
    print(f"\n{title}: Plan(goal={request.goal!r}, start={request.start.position.x:g},"
          f"{request.start.position.y:g},{request.start.position.z:g})")
    try:
        planner_stub.Plan(request, timeout=TIMEOUT_S)
    except grpc.RpcError as err:
        failure = plan_failure(err)
        print(f"  {err.code().name}: {err.details()}")
        if failure is None:
            sys.exit("  no spade.v1.PlanFailure in the status details")
        print(f"  reason {reason_name(failure)}, field {failure.field!r},"
              f" candidates {list(failure.candidates)}, distance_m {failure.distance_m:.1f}")
        if err.code() != code or failure.reason != reason:
            sys.exit(f"  expected {code.name} / {planner.FailureReason.Name(reason)}")
        return
    sys.exit("  the plan succeeded; expected a failure")


def navigate(planner_stub, goal, start, max_steps=1000):
    """Drives a Navigate stream in lockstep: send one request, read until its feedback/result/rejected.

    The robot walks the route: after each feedback it reports itself at the next pose of the
    latest RouteUpdate.local after Feedback.current_pose_id.
    """
    requests = queue.Queue()
    responses = planner_stub.Navigate(iter(requests.get, None))  # None ends the client's side
    local = []  # the latest RouteUpdate.local

    def send(request):
        requests.put(request)
        for msg in responses:
            kind = msg.WhichOneof("response")
            if kind == "route":
                local[:] = msg.route.local
                print(f"  [{msg.goal_seq}] route: {len(msg.route.local)} local poses,"
                      f" targets {list(msg.route.global_route.target_ids)}")
            elif kind == "event":
                print(f"  [{msg.goal_seq}] event {planner.EventKind.Name(msg.event.kind)}")
            else:  # feedback, result or rejected: the last answer to this request
                return kind, getattr(msg, kind)
        sys.exit("  the server ended the navigation stream")

    try:
        print(f"\nNavigate({goal!r})")
        kind, msg = send(planner.NavigateRequest(goal=planner.NavigateGoal(goal=goal, start=start)))
        for step in range(max_steps):
            if kind != "feedback":
                break
            ids = [p.pose_id for p in local]
            i = ids.index(msg.current_pose_id) if msg.current_pose_id in ids else -1
            if i + 1 >= len(local):
                sys.exit(f"  no next pose after {msg.current_pose_id} on the local route")
            nxt = local[i + 1]
            if step % 10 == 0:
                print(f"  feedback: at pose {msg.current_pose_id},"
                      f" {msg.distance_remaining_m:.1f} m left; moving to pose {nxt.pose_id}")
            kind, msg = send(planner.NavigateRequest(robot_state=types.RobotPose(position=nxt.position)))
        if kind == "rejected":
            sys.exit(f"  rejected: {reason_name(msg.failure)}: {msg.failure.message}")
        if kind != "result":
            sys.exit(f"  no result after {max_steps} steps")
        print(f"  result {planner.ResultCode.Name(msg.code)} at pose {msg.pose_id} after {step} steps")
        if msg.code != planner.RESULT_CODE_REACHED:
            sys.exit(f"  {reason_name(msg.failure)}: {msg.failure.message}")
    finally:
        requests.put(None)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--addr", default="127.0.0.1:50051", help="server address (default %(default)s)")
    ap.add_argument("--start", help="target name to start at (default: the first target)")
    ap.add_argument("--goal", help="target name to go to (default: the last target)")
    ap.add_argument("--no-navigate", action="store_true", help="skip the Navigate stream demo")
    args = ap.parse_args()

    with grpc.insecure_channel(args.addr) as channel:
        store = store_pb2_grpc.StoreStub(channel)
        graph = scene_graph_pb2_grpc.SceneGraphStub(channel)
        planner_stub = planner_pb2_grpc.PlannerStub(channel)

        stats = store.GetStats(store_pb2.GetStatsRequest(), timeout=TIMEOUT_S)
        print(f"store at {args.addr}: revision {stats.revision}, {stats.targets} targets,"
              f" {stats.levels} levels, {stats.poses} poses, {stats.features} features,"
              f" {stats.traversable_edges} traversable edges")

        # Targets by name: discover them, then look the chosen ones up by exact name.
        targets = list(all_targets(graph))
        if len(targets) < 2:
            sys.exit("the map needs at least two targets")
        print(f"targets: {', '.join(t.name for t in targets[:8])}, ...")
        start_name = args.start or targets[0].name
        goal_name = args.goal or targets[-1].name
        try:
            start_target = graph.FindByName(sg.FindByNameRequest(parent_id=0, name=start_name),
                                            timeout=TIMEOUT_S)
        except grpc.RpcError as err:
            sys.exit(f"start target {start_name!r}: {err.code().name}: {err.details()}")
        start = pose_near(graph, start_target)
        p = start.position
        print(f"start: nearest pose to target {start_name!r} at ({p.x:.1f}, {p.y:.1f}, {p.z:.1f})")

        goal = f"GoTo {goal_name}"
        print(f"\nPlan({goal!r})")
        try:
            reply = planner_stub.Plan(planner.PlanRequest(start=start, goal=goal), timeout=TIMEOUT_S)
        except grpc.RpcError as err:
            failure = plan_failure(err)
            why = f" ({reason_name(failure)}, candidates {list(failure.candidates)})" if failure else ""
            sys.exit(f"  {err.code().name}: {err.details()}{why}")
        print(f"  revision {reply.revision}")
        print_route(reply.route)

        expect_failure(planner_stub, "unknown goal",
                       planner.PlanRequest(start=start, goal=f"GoTo {goal_name}x"),
                       grpc.StatusCode.NOT_FOUND, planner.FAILURE_REASON_GOAL_UNKNOWN)
        far = types.RobotPose(position=types.Vec3(x=1e6, y=1e6, z=0))
        expect_failure(planner_stub, "start off the map", planner.PlanRequest(start=far, goal=goal),
                       grpc.StatusCode.FAILED_PRECONDITION, planner.FAILURE_REASON_START_NOT_LOCALIZABLE)

        if not args.no_navigate:
            navigate(planner_stub, goal, start)
    print("\nok")


if __name__ == "__main__":
    try:
        main()
    except grpc.RpcError as err:  # anything not handled above is unexpected
        sys.exit(f"unexpected gRPC error: {err.code().name}: {err.details()}")
