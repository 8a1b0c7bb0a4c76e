//! A real router and real clients on loopback: typed pub/sub, garbage dropped and counted,
//! latest-only subscribers, liveliness.

use std::time::{Duration, Instant};

use omni_protocol::{Header, Message, PoseEstimate, RobotName, Twist2, TwistCmd, encode};
use omni_runtime::Node;

mod common;
use common::{client, free_port, router};

async fn eventually(what: &str, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(10);
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

fn pose(x: f64) -> PoseEstimate {
    PoseEstimate {
        header: Header::default(),
        pose: omni_protocol::Pose2 { x, ..Default::default() },
        twist: Twist2::ZERO,
        gaps: 0,
        last_gap_s: 0.0,
        covariance: [0.0; 6],
        through: None,
    }
}

fn twist(vx: f64) -> TwistCmd {
    TwistCmd { header: Header::default(), twist: Twist2::new(vx, 0.0, 0.0) }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn typed_pubsub_drops_garbage_and_keeps_only_the_newest_command() {
    let port = free_port();
    let _router = router(port).await;
    let a = Node::start("a", &client(port, "rt1")).await.unwrap();
    let b = Node::start("b", &client(port, "rt1")).await.unwrap();
    a.wait_for(&["a", "b"], Duration::from_secs(10)).await.unwrap();

    // A state stream blocks under congestion: a FIFO subscriber gets every sample, in order.
    let mut poses = b.subscriber::<PoseEstimate>().await.unwrap();
    let pose_publisher = a.publisher::<PoseEstimate>().await.unwrap();
    let matched = pose_publisher.wait_for_subscriber(Duration::from_secs(10)).await;
    assert!(matched, "the pose subscription never matched");
    for i in 0..10 {
        pose_publisher.put(pose(100.0 + f64::from(i))).await.unwrap();
    }
    let mut got = Vec::new();
    while got.len() < 10 {
        let next = tokio::time::timeout(Duration::from_secs(10), poses.recv()).await;
        let r = next.expect("a blocking stream delivers every sample").unwrap();
        got.push(r.msg);
    }
    assert_eq!(
        got.iter().map(|m| m.pose.x).collect::<Vec<_>>(),
        (0..10).map(|i| 100.0 + f64::from(i)).collect::<Vec<_>>()
    );
    // Headers are stamped in order by the publisher.
    assert!(got.windows(2).all(|w| w[1].header.seq == w[0].header.seq + 1));

    // A command stream drops under congestion (the newest supersedes): what arrives arrives in
    // order, and the latest-only subscriber holds the newest command received, once.
    let mut fifo = b.subscriber::<TwistCmd>().await.unwrap();
    let mut latest = b.latest::<TwistCmd>().await.unwrap();
    let publisher = a
        .source_publisher::<TwistCmd>(&omni_protocol::SourceName::new("teleop").unwrap())
        .await
        .unwrap();
    assert_eq!(publisher.key().to_string(), "omni/rt1/cmd/twist/teleop");
    let matched = publisher.wait_for_subscriber(Duration::from_secs(10)).await;
    assert!(matched, "the twist subscription never matched");
    for i in 0..10 {
        publisher.put(twist(100.0 + f64::from(i))).await.unwrap();
    }
    // Everything that is coming has come once the stream has been quiet for a while.
    let mut arrived = Vec::new();
    while let Ok(Some(r)) = tokio::time::timeout(Duration::from_millis(500), fifo.recv()).await {
        arrived.push(r.msg);
    }
    let vx: Vec<f64> = arrived.iter().map(|m| m.twist.vx).collect();
    assert!(!vx.is_empty(), "the whole burst was dropped");
    assert!(vx.iter().all(|v| (100.0..=109.0).contains(v)), "{vx:?}");
    assert!(vx.windows(2).all(|w| w[1] > w[0]), "reordered or repeated: {vx:?}");
    assert!(arrived.windows(2).all(|w| w[1].header.seq > w[0].header.seq), "{arrived:?}");
    let newest = *vx.last().expect("not empty");
    assert_eq!(latest.take_new().expect("the newest command").msg.twist.vx, newest);
    assert!(latest.take_new().is_none(), "a command is taken once");

    // Garbage, a pose on the twist key, and a NaN twist: all dropped and counted.
    let raw = a.session();
    let key = "omni/rt1/cmd/twist/teleop";
    raw.put(key, vec![1u8, 2, 3]).encoding(TwistCmd::ENCODING).await.unwrap();
    raw.put(
        key,
        encode(&PoseEstimate {
            header: Header::default(),
            pose: Default::default(),
            twist: Twist2::ZERO,
            gaps: 0,
            last_gap_s: 0.0,
            covariance: [0.0; 6],
            through: None,
        }),
    )
    .encoding(PoseEstimate::ENCODING)
    .await
    .unwrap();
    let mut nan = twist(0.0);
    nan.twist.wz = f64::NAN;
    raw.put(key, encode(&nan)).encoding(TwistCmd::ENCODING).await.unwrap();
    let stats = std::sync::Arc::clone(fifo.stats());
    eventually("three undecodable samples", || stats.undecodable() == 3).await;
    assert!(fifo.try_recv().is_none(), "nothing undecodable is passed on");
    assert!(latest.take_new().is_none());

    b.close("test").await;
    a.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robots_do_not_hear_each_other_and_liveliness_reports_missing_nodes() {
    let port = free_port();
    let _router = router(port).await;
    let one = Node::start("controller", &client(port, "one")).await.unwrap();
    let two = Node::start("controller", &client(port, "two")).await.unwrap();
    let err =
        one.wait_for(&["controller", "planner"], Duration::from_millis(300)).await.unwrap_err();
    assert!(err.to_string().contains("planner"), "{err}");
    // Robot two's token reaches the router in its own time: ask until it is there.
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let live = omni_runtime::liveliness::alive(one.session(), &RobotName::new("two").unwrap())
            .await
            .unwrap();
        let live: Vec<String> = live.into_iter().collect();
        if !live.is_empty() || Instant::now() >= deadline {
            assert_eq!(live, vec!["controller".to_string()]);
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }

    let sub = two.subscriber::<TwistCmd>().await.unwrap();
    let publisher = one
        .source_publisher::<TwistCmd>(&omni_protocol::SourceName::new("teleop").unwrap())
        .await
        .unwrap();
    for _ in 0..20 {
        publisher.put(twist(1.0)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert_eq!(sub.stats().received(), 0);
    one.close("test").await;
    two.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn decoding_subscriptions_hand_over_bad_samples_and_raw_ones_see_every_key() {
    use std::sync::{Arc, Mutex};
    let port = free_port();
    let _router = router(port).await;
    let a = Node::start("a", &client(port, "rt2")).await.unwrap();
    let b = Node::start("b", &client(port, "rt2")).await.unwrap();
    a.wait_for(&["a", "b"], Duration::from_secs(10)).await.unwrap();

    let good = Arc::new(Mutex::new(Vec::new()));
    let bad = Arc::new(Mutex::new(Vec::new()));
    let (g, e) = (good.clone(), bad.clone());
    let twists = b
        .subscribe::<TwistCmd>(
            move |r| g.lock().unwrap().push(r.msg.twist.vx),
            move |s, err| e.lock().unwrap().push((s.key().to_owned(), err.to_string())),
        )
        .await
        .unwrap();
    let keys = Arc::new(Mutex::new(Vec::new()));
    let k = keys.clone();
    let raw = b
        .subscribe_raw("omni/rt2/**", move |s| {
            k.lock().unwrap().push((
                s.key().to_owned(),
                s.encoding().to_string(),
                s.payload().len(),
            ))
        })
        .await
        .unwrap();

    let publisher = a
        .source_publisher::<TwistCmd>(&omni_protocol::SourceName::new("teleop").unwrap())
        .await
        .unwrap();
    assert!(publisher.wait_for_subscriber(Duration::from_secs(10)).await);
    let poses = a.publisher::<PoseEstimate>().await.unwrap();
    let mut n = 0.0;
    while twists.stats().received() == 0 {
        publisher.put(twist(n)).await.unwrap();
        n += 1.0;
        tokio::time::sleep(Duration::from_millis(20)).await;
        assert!(n < 500.0, "subscription never matched");
    }
    let pose = PoseEstimate {
        header: Header::default(),
        pose: Default::default(),
        twist: Twist2::ZERO,
        gaps: 0,
        last_gap_s: 0.0,
        covariance: [0.0; 6],
        through: None,
    };
    let sent = poses.put(pose).await.unwrap();
    assert_eq!(sent.header.seq, 0, "the publisher stamps the header");
    let garbage =
        a.raw_publisher("omni/rt2/cmd/twist/teleop", TwistCmd::ENCODING.into()).await.unwrap();
    garbage.put(vec![1u8, 2, 3]).await.unwrap();

    eventually("the undecodable twist", || bad.lock().unwrap().len() == 1).await;
    let (key, err) = bad.lock().unwrap()[0].clone();
    assert_eq!(key, "omni/rt2/cmd/twist/teleop");
    assert!(err.contains("TwistCmd"), "{err}");
    assert_eq!(twists.stats().undecodable(), 1);
    assert!(good.lock().unwrap().iter().all(|vx| vx.is_finite()));
    eventually("the pose on the raw subscription", || {
        keys.lock()
            .unwrap()
            .iter()
            .any(|(k, e, _)| k == "omni/rt2/state/pose" && e.contains("PoseEstimate"))
    })
    .await;
    eventually("the garbage on the raw subscription", || {
        keys.lock().unwrap().iter().any(|(k, _, len)| k == "omni/rt2/cmd/twist/teleop" && *len == 3)
    })
    .await;
    assert!(raw.stats().received() >= 3);
    drop((twists, raw));
    b.close("test").await;
    a.close("test").await;
}
