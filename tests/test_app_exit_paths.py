"""Exit paths of the offboard app: Hold (or Land) re-sent until the heartbeat confirms it, the
vehicle never left in OFFBOARD without setpoints, and after a failsafe the companion listens
(bounded) and logs what the autopilot did on its own. Against the scripted stand-in autopilot
of test_app_sequence (its clock, the in-memory link)."""

from __future__ import annotations

from dataclasses import dataclass

from test_app_sequence import FakePx4, fly, sent_by_client

from companion.app import options


@dataclass
class BlackoutThenOwnFailsafe(FakePx4):
    """After `blackout_after` periods armed: silent (everything received is lost) for
    `blackout_s`, then back with PX4's own failsafe: Hold, Land `own_land_after` periods
    later, disarmed on the ground `own_disarm_after` periods after that (issue 12: the
    companion's Hold commands were lost, it saw PX4's Hold and left, not knowing PX4 lands)."""

    blackout_s: float = 1.0
    own_land_after: int = 100
    own_disarm_after: int = 50
    lost_during_blackout: int = 0

    async def run(self) -> None:
        await self._recv_until(lambda m: self.handle(m) or True, 5.0)
        while True:
            since_arm = None if self.k_armed is None else self.k - self.k_armed
            if since_arm is not None and since_arm >= (self.blackout_after or 0):
                break
            self.burst()
            await self._recv_until(self.handle, 1.0)
            self.k += 1
        self.blackout_at = self.k

        def lose(m) -> bool:
            self.lost_during_blackout += 1
            return False

        await self._recv_until(lose, self.blackout_s)  # the scripted blackout's length
        self.main_mode, self.sub_mode = 4, 3  # PX4's own failsafe: Hold
        self.heartbeat()
        for i in range(self.own_land_after + self.own_disarm_after + 200):
            if i == self.own_land_after:
                self.main_mode, self.sub_mode = 4, 6  # ... then it lands
                self.heartbeat()
            if i == self.own_land_after + self.own_disarm_after:
                self.armed = False
                self.heartbeat()
            self.burst()
            await self._recv_until(self.handle, 0.01)  # free-running: one period per 10 ms
            self.k += 1


def test_after_a_failsafe_it_listens_until_the_vehicle_is_safe_and_logs_what_px4_did(tmp_path, run_async):
    result, fake, _app, _machine, lines = run_async(
        fly(tmp_path, fake_cls=BlackoutThenOwnFailsafe, blackout_after=40), timeout_s=30
    )
    assert result.exit_code == options.EXIT_FAILSAFE, (result.reason, lines)
    assert fake.lost_during_blackout >= 1  # the first Hold requests were lost
    # Hold was requested again until the heartbeat showed it (here PX4's own Hold)
    assert any(ln.startswith("vehicle in Hold") for ln in lines), lines
    # it kept listening: PX4's Land and the disarm are in the progress lines and the stats
    assert any("vehicle on its own: now LAND, armed" in ln for ln in lines), lines
    assert any("vehicle on its own: now LAND, disarmed" in ln for ln in lines), lines
    after = result.stats["vehicle_after_exit"]
    assert [e["mode"] for e in after if e["event"] == "vehicle changed"][:2] == ["LAND", "LAND"]
    assert after[-1]["armed"] is False
    assert not fake.armed


def test_arming_refused_in_offboard_leaves_the_vehicle_in_hold(tmp_path, run_async):
    result, fake, _app, _machine, lines = run_async(fly(tmp_path, arm_denials=99), timeout_s=30)
    assert result.exit_code == options.EXIT_ERROR, (result.reason, lines)
    assert "refused to arm" in result.reason
    # the stream stopped, so the vehicle must not be left in OFFBOARD: Hold asked for and shown
    assert (fake.main_mode, fake.sub_mode) == (4, 3), lines
    holds = [m for _, _, m in sent_by_client(fake, "COMMAND_LONG") if m.command == 176 and m.param2 == 4]
    assert holds
